# A 4x4 stride-4 patch stem, then 3x3 convolutions and 256-wide layers: the defaults of
# ModelConfig in lgpmarl/config.py (README, "Learning", says what the stem costs and buys).
name: lean
