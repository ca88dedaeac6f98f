# Reward the drop of the model's squared error against the ground truth around the vehicle: the truth
# enters the reward only (training); the policy still sees the model (docs/method.md, "Rewards").
kind: error
