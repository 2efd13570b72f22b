# Input augmentations of the depth and pose nets (losses always use the clean frames).
noise: null
erasing: null
