"""DENSE / Seeing Through Fog: on-disk formats (:mod:`.formats`), LiDAR ground truth and the
clutter filter (:mod:`.lidar`), the md4all reader (:mod:`.dataset`)."""
