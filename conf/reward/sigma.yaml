# Reward the change of the model uncertainty.
kind: sigma
