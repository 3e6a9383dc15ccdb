# The docs site: `pip install -e ".[docs]"` then `mkdocs build --strict` (warnings are errors) or `mkdocs serve`.
# docs/gen_pages.py generates the scenario and CLI references (from the code), the plugin tutorial's code (from
# examples/), the results (from a `visloss compare` folder: VISLOSS_DOCS_RESULTS, or the compare it runs).
site_name: visloss
site_description: Visual features under total image loss (Folio & Cadenat, IROS 2008)
repo_url: https://github.com/visloss/visloss
docs_dir: docs
site_dir: site
strict: true
theme:
  name: readthedocs
exclude_docs: |
  gen_pages.py
nav:
  - Getting started: index.md
  - Commands: commands.md
  - Estimators and plugins:
      - The estimator interface: estimators.md
      - A complete plugin: plugin-example.md
      - Platforms and features: platforms.md
  - Your robot's logs: logs.md
  - Reference:
      - Scenario files: reference/scenario.md
      - Command line: reference/cli.md
      - API: api.md
  - The paper's corrections: model.md
  - Results: results.md
  - Kalman filters: filters.md
  - Measurements: measurements.md
  - Mutation testing: mutation.md
  - Changelog: changelog.md
plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
