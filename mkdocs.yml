# The documentation site: the guides in docs/, the API reference from the docstrings
# (mkdocstrings), the rendered tutorials (notebooks/*.ipynb, made by scripts/render_notebooks.py).
# Build: pip install -e '.[docs]' && mkdocs build --strict -d site   (tests/test_docs_site.py)
site_name: cdsp
site_description: Contracting dynamical-system movement primitives learned with CasADi/IPOPT, with certificates
docs_dir: docs
repo_url: ""
strict: true
use_directory_urls: false  # the built site opens from the file system too

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

hooks:
  - scripts/mkdocs_hooks.py  # adds notebooks/*.ipynb to the site

plugins:
  - search
  - mkdocs-jupyter:
      include: ["notebooks/*.ipynb"]
      execute: false  # rendered with their outputs by scripts/render_notebooks.py
      cache: false
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - scripts/griffe_roles.py  # Sphinx roles (:func:`x`) in the docstrings as code
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # parameters are typed in the signatures, not the docstrings
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: false  # true formats every signature in a subprocess (slow)
            show_signature_annotations: true
            signature_crossrefs: false
            show_symbol_type_heading: true
            show_if_no_docstring: false

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

nav:
  - Home: index.md
  - User guides:
      - Reading recordings: guide/recordings.md
      - Robots: guide/robots.md
      - Intention inference: guide/intent.md
      - Benchmarks: guide/benchmarks.md
      - Deploying without Python (C export): export.md
      - Skill libraries, tuning and Ray: scale.md
  - Tutorials:
      - Position primitives: notebooks/01_position_primitives.ipynb
      - State-dependent metric: notebooks/02_state_dependent_metric.ipynb
      - Orientation and pose: notebooks/03_orientation_and_pose.ipynb
      - Baxter playback: notebooks/04_baxter_playback.ipynb
      - Intention inference: notebooks/05_intention_inference.ipynb
  - Background:
      - Design (the mathematics): design.md
      - Fitting: fitting.md
      - Certified accuracy (cdsp-warp): certified_accuracy.md
      - Certificates: certificate.md
      - Orientation timing: orientation_timing.md
      - Recordings (reference): recordings.md
      - Command line: command_line.md
      - Benchmarks (protocols): benchmarks.md
      - Architecture: architecture.md
  - API reference:
      - cdsp: api/cdsp.md
      - Errors: api/exceptions.md
      - Demonstrations and data: api/data.md
      - Primitives: api/primitives.md
      - Certificates: api/certificates.md
      - Learning options: api/learn.md
      - Recordings: api/recordings.md
      - Intention inference: api/intent.md
      - Robots: api/robots.md
      - C export: api/export.md
      - Skill libraries: api/skills.md
