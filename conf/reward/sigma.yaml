defaults:
  - reward_schema
kind: sigma   # reward the change of the model uncertainty
