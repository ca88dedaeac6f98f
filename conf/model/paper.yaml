# The public implementation's exact sizes (13.6 M weights in the first linear layer); use it with
# observation=paper for the paper's whole set-up.
name: paper
convs: [[64, 3, 1], [32, 3, 1], [16, 3, 1]]
hidden: [512, 256, 256, 256]
