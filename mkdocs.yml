site_name: torchmanifold
site_description: Learn skill manifolds from example robot motions; plan, avoid obstacles and control reactively on them.
docs_dir: docs
# mkdocs build --strict must pass offline: no plugin or theme feature here fetches anything at
# build time, and the pages load no external fonts, scripts or styles (maths is plain text, the
# architecture diagram is text).
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: indigo

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Your own robot: own-robot.md
  - Library tour: library-tour.md
  - 3-D viewer: viewer.md
  - API reference:
      - reference/index.md
      - Robots and skills: reference/robots-skills.md
      - Manifold: reference/manifold.md
      - Planning: reference/planning.md
      - Control: reference/control.md
      - Building blocks: reference/building-blocks.md
      - Experiments: reference/experiments.md
  - Reproductions: reproductions.md
  - Benchmarks: benchmarks.md
  - Design choices: design.md
  - Architecture: architecture.md

exclude_docs: |
  animations.py
  figures.py
  griffe_same_name.py
  hooks.py

# bench/render.py replaces the <!-- bench-results --> marker of benchmarks.md with tables made
# from bench/results/*.json
hooks:
  - bench/render.py
  - docs/hooks.py          # docstrings' :func:`x` roles read as code

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - docs/griffe_same_name.py:SameNameImports
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
              # a Returns section is one prose item (its continuation lines are not indented,
              # and ":class:`X`" is not a "name: description" pair)
              returns_multiple_items: false
              returns_named_value: false
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 3

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
