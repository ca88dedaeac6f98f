# The public implementation's exact sizes (13.6 M weights in the first linear layer), on the
# paper's map-frame observations.
defaults:
  - model_schema
name: paper
view: map
trail: 0
coverage: false
convs: [[64, 3, 1], [32, 3, 1], [16, 3, 1]]
hidden: [512, 256, 256, 256]
head: 64
