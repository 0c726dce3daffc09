# The documentation site: `make docs` builds it into site/ with --strict (any warning fails).
site_name: snmm-swarm
site_description: >-
  Skew-normal mixture models, obstacle-aware distribution path planners and a PettingZoo
  swarm environment
docs_dir: docs
site_dir: site
strict: true
# Build machinery under docs/, not pages.
exclude_docs: |
  hooks/
# Links are checked: a link to a missing page, file or anchor is a warning, so an error.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: teal
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      primary: teal
      toggle:
        icon: material/brightness-4
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  # performance.md includes BENCHMARKS.md from the repository root: one text, two places.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            # A package page lists what its __all__ exports, nothing else.
            filters: public
            show_submodules: false
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            members_order: source
            heading_level: 2
            extensions:
              # `#: comment` above a constant is its docstring, as in Sphinx.
              - griffe_sphinx
              # Sphinx roles become cross-references (a stale one fails the build) and
              # wrapped table rows are merged: docs/hooks/griffe_rst.py.
              - docs/hooks/griffe_rst.py:RstMarkup

nav:
  - Home: index.md
  - The command: command.md
  - Environment manual: environment.md
  - Benchmark suite and leaderboard: benchmark.md
  - Experiments: experiments.md
  - Training: training.md
  - Scale: scale.md
  - Ray: ray.md
  - Performance (BENCHMARKS.md): performance.md
  - API reference:
      - api/index.md
      - planners: api/planners.md
      - swarm_env: api/swarm_env.md
      - ForestEnv (forest_v0): api/forest_env.md
      - ForestEnvV1 (forest_v1): api/forest_env_v1.md
      - agents: api/agents.md
