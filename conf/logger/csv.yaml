defaults:
  - logger_schema
backend: csv      # scalars in <run dir>/csv, figures in <run dir>/figures
mode: offline
project: lgpmarl
group: null
progress: true
