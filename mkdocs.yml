site_name: torchrl_crowd
site_description: Batched crowd-navigation environments, rule-based and diversity-aware learned crowds, and robot navigation training on TorchRL.
repo_name: torchrl_crowd
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      accent: deep orange

exclude_docs: |
  gen_figures.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - footnotes
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

extra_javascript:
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # docstrings state types and shapes in prose ("``[B, A, 2]`` metres"), and group
              # parameters sharing a description ("x, y: ..."): neither is an error here
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true

nav:
  - Home: index.md
  - Installation: installation.md
  - Quickstart: quickstart.md
  - TensorDict layout: tensordict.md
  - TorchRL, PettingZoo, VMAS, gymnasium: interop.md
  - Scenarios:
      - scenarios/index.md
      - Circle cross: scenarios/circle_cross.md
      - Square cross: scenarios/square_cross.md
      - Open room: scenarios/open_room.md
      - Custom room: scenarios/room.md
      - Replay: scenarios/replay.md
  - Crowd models: crowds.md
  - SPDiff, the data-driven crowd: spdiff.md
  - Method: method.md
  - Training: training.md
  - Scaling out: scaling.md
  - Model zoo: zoo.md
  - Robot navigation: robots.md
  - On a real robot: real_robot.md
  - Recipes: recipes.md
  - Evaluation: evaluation.md
  - Real data: data.md
  - Benchmarks: benchmarks.md
  - Reliability: reliability.md
  - API reference:
      - api/index.md
      - torchrl_crowd.sim: api/sim.md
      - torchrl_crowd.scenarios: api/scenarios.md
      - torchrl_crowd.envs: api/envs.md
      - torchrl_crowd.crowds: api/crowds.md
      - torchrl_crowd.modules: api/modules.md
      - torchrl_crowd.transforms: api/transforms.md
      - torchrl_crowd.robots: api/robots.md
      - torchrl_crowd.objectives: api/objectives.md
      - torchrl_crowd.hooks: api/hooks.md
      - torchrl_crowd.data: api/data.md
      - torchrl_crowd.eval: api/eval.md
      - torchrl_crowd.render: api/render.md
