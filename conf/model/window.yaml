# For observation=window (41 x 41 frames of 12 channels on any lake): 3x3 convolutions with two
# stride-2 steps keep a 7 x 7 grid of features (lean's 4x4 stride-4 stem would leave 2 x 2), at
# lean's widths (16/32/32): 1.45x the training frames/s of 32/64/64 on 150x121 (docs/lake.md).
name: window
convs: [[16, 3, 2], [32, 3, 2], [32, 3, 1]]
