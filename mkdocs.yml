site_name: hypoidjax
site_description: Differentiable nonlinear dynamics of vehicle drivelines with a hypoid gear pair, in JAX
repo_name: hypoidjax
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Command line: cli.md
  - Configuration files: configs.md
  - The model: model.md
  - Methods and measurements: methods.md
  - Measurement log: measurements.md
  - Components: components.md
  - Studies: studies.md
  - Contact data format: contact_data_format.md
  - Distributed runs: distributed.md
  - Tutorials: []  # filled from notebooks/ by docs/hooks/notebooks_nav.py
  - API reference:
      - api/index.md
      - api/systems.md
      - api/harmonic-balance.md
      - api/bifurcations.md
      - api/integration.md
      - api/sensitivity.md
      - api/components.md
      - api/other.md
      - api/io.md
      - api/studies.md
      - api/internals.md

hooks:
  - docs/hooks/api_pages.py
  - docs/hooks/notebooks_nav.py

exclude_docs: |
  hooks/

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            separate_signature: true
            show_signature_annotations: false
            heading_level: 2
            relative_crossrefs: true
            scoped_crossrefs: true
