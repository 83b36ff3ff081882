# The documentation site: `pip install -e ".[docs]"`, then `mkdocs build --strict` (or
# `mkdocs serve`) from here. Built offline; tests/test_docs.py builds it with warnings as errors.
site_name: qm-pin
site_description: Quadrotor manipulation system on Pinocchio and CasADi
docs_dir: docs
exclude_docs: |
  hooks/
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: readthedocs
  highlightjs: false        # no CDN: the site reads no file from the network
  navigation_depth: 3

extra_css:
  - css/extra.css

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.snippets:      # benchmarks/README.md, examples/README.md, CHANGELOG.md
      base_path: [!relative $config_dir]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            filters: public           # exactly the names of __all__
            show_submodules: false
            show_if_no_docstring: true
            show_root_heading: false
            show_root_toc_entry: false
            show_source: false
            heading_level: 2
            members_order: source
            show_signature_annotations: true
            docstring_style: google
            extensions:
              - docs/hooks/griffe_exports.py:ExportsOverSubmodules

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Requirements: requirements.md
  - The model: model.md
  - Conventions: conventions.md
  - Validation and errata: validation.md
  - Simulation: simulation.md
  - Optimisation: optimisation.md
  - The constrained solver: solver.md
  - Model-predictive control: mpc.md
  - Studies: studies.md
  - Viewer: viewer.md
  - Bring your own URDF: urdf.md
  - Reliability: reliability.md
  - Benchmarks: benchmarks.md
  - Examples: examples.md
  - Python API:
      - qm_pin: api/qm_pin.md
      - ocp: api/ocp.md
  - Changelog: changelog.md
