defaults:
  - logger_schema
backend: wandb
mode: offline     # offline: runs land in <run dir>/wandb, `wandb sync` uploads them; online needs a key
project: lgpmarl
group: null       # null: the sweep's directory name (multirun) or "single"
progress: true    # console progress bar with ETA
