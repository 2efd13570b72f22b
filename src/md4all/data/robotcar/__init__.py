"""Oxford RobotCar (spec §3, formats spec Part A): on-disk formats (:mod:`.formats`), camera and
laser maths (:mod:`.camera`, :mod:`.poses`, :mod:`.laser`), the preparation behind
``python -m md4all.data robotcar prepare`` (:mod:`.prepare`) and the reader
:class:`md4all.data.robotcar.dataset.RobotCarDepth`.

Nothing is imported here, so the preparation workers do not pay for torch.
"""
