site_name: flexjoint
site_description: Modelling, simulation, tuning and control of flexible-joint robot manipulators
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy
  palette:
    primary: indigo
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: !ENV [FLEXJOINT_DOCS_EXECUTE, true]
      allow_errors: false
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
not_in_nav: |
  /api/
  /examples/*
  /identification/*
  /calibration/*
exclude_docs: |
  hooks.py
  calibration/runs/
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - The command line: guide/command-line.md
      - Scenarios: guide/scenarios.md
      - Scenario keys: reference/scenario-keys.md
      - Python: guide/python.md
      - Controllers: controllers.md
      - Your own controller: custom-controllers.md
      - Robot files (URDF): guide/robot-files.md
      - Electric drives: electric.md
      - Identification: identification.md
      - C and FMUs: guide/out-of-python.md
      - Export in detail: export.md
      - The arm in the browser: view.md
  - Notebooks:
      - Simulation 1: notebooks/01_reproduce_simulation_1.ipynb
      - Your own controller: notebooks/02_custom_controller.ipynb
      - A Monte Carlo study: notebooks/03_monte_carlo.ipynb
      - Tuning: notebooks/04_tuning.ipynb
  - Studies:
      - A fair comparison: fair-comparison.md
      - Calibration: calibration.md
      - Robustness: robustness.md
      - Robustness, calibrated drives: robustness-calibrated.md
      - Electric drives compared: electric-comparison.md
      - Real robots: robots.md
  - API reference: api/index.md
  - Architecture: architecture.md
  - Reading the paper: paper-notes.md
