site_name: tdcontrol
site_description: Model-free trajectory tracking control of robot manipulators
docs_dir: docs
strict: true
exclude_docs: |
  gallery.py
  _griffe_tdcontrol.py
hooks:
  - docs/gallery.py
theme:
  name: material
  font: false          # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Paper reproduction: reproduction.md
  - Controllers and equations: equations.md
  - Add a law: extending.md
  - Comparison baselines: baselines.md
  - Your own robot: own-robot.md
  - Plant effects: plant-effects.md
  - Robustness study: robustness.md
  - Velocity estimators: estimators.md
  - Task space: task_space.md
  - Deployment: deployment.md
  - Studies at scale: scale.md
  - Command line: cli.md
  - Reliability: reliability.md
  - Gallery: gallery.md
  - API reference: api.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              # `#:` comments above attributes are their docstrings
              - griffe_sphinx
              # Sphinx roles -> cross-references, `a, b: ...` items -> one per name
              - docs/_griffe_tdcontrol.py:SphinxIdioms
            docstring_style: google
            docstring_options:
              # The docstrings give types in the signature, not in the Args sections; every
              # documented parameter must exist (grouped ones are split by the extension).
              warn_missing_types: false
              warn_unknown_params: true
            docstring_section_style: table
            merge_init_into_class: true
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_source: false
            members_order: source
            heading_level: 3
validation:
  links:
    not_found: warn
    anchors: warn
