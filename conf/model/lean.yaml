# Strided encoder: ~15x cheaper per update than the public implementation's network on 2 cores.
defaults:
  - model_schema
name: lean
convs: [[16, 5, 1], [32, 3, 2], [32, 3, 2]]  # [out_channels, kernel, stride]
hidden: [256, 256, 256]                       # fully connected widths
head: 64                                      # value / advantage head width
