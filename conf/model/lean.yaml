# A 4x4 stride-4 patch stem, then 3x3 convolutions and 256-wide layers: the defaults of
# ModelConfig in lgpmarl/config.py (docs/method.md, "Components", gives its sizes and cost;
# docs/changelog.md#learning-history says what the stem buys).
name: lean
