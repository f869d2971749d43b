# The documentation site: `mkdocs serve` shows it locally, `mkdocs build --strict` checks it
# (tests/test_docs.py runs the latter). Install with `python -m pip install -e '.[docs]'`.
site_name: msmatool
site_description: Identify, invert and control hysteretic smart-material actuators
docs_dir: docs
strict: true
exclude_docs: |
  *.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.betterem:
      smart_enable: all

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Guides:
      - Identify and validate: identify.md
      - Compensate: compensate.md
      - Control and tune on your actuator: control.md
      - Families and several logs: families.md
      - Batches and clusters: batches.md
      - Firmware (export-c): firmware.md
      - Report: report.md
      - The model file: model-file.md
      - Exit codes and output: exit-codes.md
  - Command reference: reference.md
  - Benchmarks: benchmarks.md
  - Design: design.md
  - Layout: layout.md
  - API:
      - Operators and the MPIM: api/hysteresis.md
      - The adaptive controller: api/controller.md
