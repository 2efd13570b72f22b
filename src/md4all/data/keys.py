"""The batch contract: the keys, shapes and meanings of one sample.

Every dataset returns a dict with these keys (after the DataModule's transforms); every method
reads only these keys. Frame ids are ints: 0 is the key frame, -1 / +1 its temporal neighbours.

======================  ==========================  ===========================================
key                     type / shape                meaning
======================  ==========================  ===========================================
``IMAGE``               dict[int, [3,H,W]] float    clean easy frames in [0, 1] at network size;
                                                    the photometric losses and the DD teacher
                                                    read these
``IMAGE_POSE``          dict[int, [3,H,W]] float    pose-net inputs: the easy frames, colour
                                                    jittered / noised like the depth input, but
                                                    never translated
``IMAGE_INPUT``         [3,H,W] float               depth-net input: the key frame, easy or
                                                    translated, augmented
``CONDITION``           str                         the real condition of the frame
                                                    (``day-clear``, ``night-rain`` ...)
``INPUT_CONDITION``     str                         the condition the depth net was fed (equals
                                                    ``CONDITION`` unless translated, then e.g.
                                                    ``night-translated``); drives normalisation
``POSE_CONDITION``      str                         the condition of the pose inputs (the real
                                                    one unless ablation A6 translates them)
``IS_TRANSLATED``       bool tensor []              whether ``IMAGE_INPUT`` is a translation
``K`` / ``INV_K``       [4,4] float                 intrinsics at network size and inverse
``POSE_GT``             dict[int, [4,4]] float      key camera -> frame ``fid`` camera (velocity
                                                    loss), only for fid != 0
``DEPTH_GT``            [1,Hg,Wg] float             sparse LiDAR depth in metres at the GT
                                                    resolution, 0 = no measurement
``SAMPLE_ID``           str                         dataset-unique id (nuScenes sample token)
======================  ==========================  ===========================================
"""

from __future__ import annotations

IMAGE = "image"
IMAGE_POSE = "image_pose"
IMAGE_INPUT = "image_input"
CONDITION = "condition"
INPUT_CONDITION = "input_condition"
POSE_CONDITION = "pose_condition"
IS_TRANSLATED = "is_translated"
K = "K"
INV_K = "inv_K"
POSE_GT = "pose_gt"
DEPTH_GT = "depth_gt"
SAMPLE_ID = "sample_id"

# Keys of the raw item a dataset reader produces before the DataModule's transforms.
FILENAME = "filename"  # dict[int, str]: image path of each frame, relative to the dataset root
DATAROOT = "dataroot"  # str: the dataset root the filenames are relative to (holds translated/)
