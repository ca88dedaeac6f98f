# Scalars in <run dir>/csv, figures in <run dir>/figures.
backend: csv
