site_name: springlike
site_description: Endpoint-stiffness identification from perturbation experiments (Hogan 1985; Mussa-Ivaldi, Hogan & Bizzi 1985)
docs_dir: docs
exclude_docs: |
  hooks/
strict: true
validation:
  anchors: warn
  unrecognized_links: warn
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Getting started: index.md
  - User guide:
      - Design a protocol: guide/design.md
      - Record: guide/record.md
      - Read your lab's format: guide/read.md
      - Fit: guide/fit.md
      - Report a study: guide/report.md
  - Formats: formats.md
  - Methods: methods.md
  - Validation: validation.md
  - Performance: performance.md
  - API reference:
      - protocols: api/protocols.md
      - synthetic: api/synthetic.md
      - ident: api/ident.md
      - reports: api/reports.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight
hooks:
  - docs/hooks/api.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
