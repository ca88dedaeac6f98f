# For observation=window (41 x 41 frames of 12 channels on any lake): 3x3 convolutions with two
# stride-2 steps keep a 7 x 7 grid of features (lean's 4x4 stride-4 stem would leave 2 x 2).
name: window
convs: [[32, 3, 2], [64, 3, 2], [64, 3, 1]]
