defaults:
  - reward_schema
kind: mu   # reward the change of the model mean
