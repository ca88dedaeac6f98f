site_name: lgpmarl
site_description: TorchRL multi-agent DQN for water-quality monitoring with local Gaussian processes on Ypacarai Lake
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
nav:
  - Home: index.md
  - The method: method.md
  - Configuration:
      - How configuration works: configuration.md
      - Configuration reference: reference/config.md
  - Training: training.md
  - Evaluation: evaluation.md
  - Your own lake: lake.md
  - Reproducing the paper: reproduce.md
  - Results:
      - Overview: results/index.md
      - The paper's grid: results/grid.md
      - How far the algae margins can go: results/oracle.md
      - Where the samples go: results/placement.md
      - "Seek the blooms: the levers": results/levers.md
      - The open scenario: results/open.md
      - The figures that need policies: results/figures.md
      - Path or model?: results/swap.md
      - The same lake at two resolutions: results/resolution.md
      - A policy trained on 6 636 water cells: results/large-lakes.md
      - One policy for any lake and any fleet: results/generalist.md
      - The authors' environment: results/authors.md
      - Model accuracy: results/accuracy.md
      - Model comparisons: results/gp-compare.md
  - Ablations:
      - Overview: ablations/index.md
      - The remaining budget as an input: ablations/budget.md
      - More missions: ablations/missions.md
      - Both levers together: ablations/combined.md
      - The learner on WQP: ablations/learner.md
      - 5-step targets on algae: ablations/nstep5-algae.md
      - 8-step targets on WQP: ablations/nstep8-wqp.md
      - A shorter horizon: ablations/horizon.md
      - The fusion of the means: ablations/fusion.md
      - Half the gradient steps: ablations/train-every.md
  - Performance: performance.md
  - Changelog: changelog.md
