# Reward the change of the model mean: the default of RewardConfig (lgpmarl/config.py).
{}
