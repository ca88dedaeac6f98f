# Agent-centred observations with a trail and a coverage channel, and a patch-stem encoder: learns
# within a quick run where the paper's set-up does not; the 4x4 stride-4 stem costs 2.3x less per
# update than a 5x5 stride-2 one (README, "Learning").
defaults:
  - model_schema
name: lean
view: centred                                 # every channel shifted so the agent sits at the centre
trail: 10                                     # the last 10 steps of its own path, fading
coverage: true                                # a sixth channel: distance to the fleet's samples
convs: [[16, 4, 4], [32, 3, 2], [32, 3, 1]]  # [out_channels, kernel, stride]: a 4x4 patch stem
hidden: [256, 256, 256]                       # fully connected widths
head: 64                                      # value / advantage head width
