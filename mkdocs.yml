site_name: dpl_aug_env
site_description: >-
  Fast, smooth imitation motions by MPC data augmentation: a MuJoCo garment pick-and-place
  environment, SARNN policies, MPC smoothing through qpsolvers, and continual learning.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - search.highlight
  palette:
    - scheme: default
      primary: indigo

hooks:
  - docs/hooks/cli_reference.py

exclude_docs: |
  hooks/

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/hooks/docstrings.py:MarkdownDocstrings
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The task:
      - The environment: environment.md
      - The scripted demonstrator: demonstrator.md
      - Physics speed: physics_speed.md
  - Smoothing and playback:
      - Smoothing: smoothing.md
      - The wrapper: speed_smoothing.md
      - Running episodes: rollout.md
  - Data and policies:
      - Datasets: data.md
      - Policies: policies.md
      - Checkpoints: checkpoints.md
  - Experiments:
      - Table I and baselines: experiments.md
      - Past 2x, every smoother and backend: past_2x.md
      - SARNN in an unseen room: unseen_room.md
      - Continual learning: continual.md
      - Benchmarks: benchmarks.md
      - RL baselines: rl.md
      - Findings: findings.md
      - v0's Table I (history): table1_v0.md
      - v0's continual run (history): continual_v0.md
  - Reproducibility: reproducibility.md
  - Reference:
      - CLI: reference/cli.md
      - API:
          - Environments: reference/api/envs.md
          - Smoothing: reference/api/smoothing.md
          - Wrappers: reference/api/wrappers.md
          - Running episodes: reference/api/rollout.md
          - Datasets: reference/api/data.md
          - Policies: reference/api/policies.md
          - Evaluation and Table I: reference/api/evaluation.md
          - Continual learning: reference/api/continual.md
          - Reinforcement learning: reference/api/rl.md
