# The manual: `pip install -e '.[docs]'`, then `mkdocs build --strict` (CI) or `mkdocs serve`.
site_name: rx90tui
site_description: Operator console and daemon for teleoperating a Stäubli RX90 arm
docs_dir: docs
exclude_docs: |
  hooks.py
# The chapters link to files outside docs/ (the shipped configuration, the screenshots) as
# ../config/… and ../screenshots/…, which also work when reading the pages in the repository;
# the hook puts those files into the site and points the links at them.
hooks:
  - docs/hooks.py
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
  - pymdownx.highlight
# Every broken link, including a missing #anchor, is a warning, and --strict fails on it.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
# A maintainers' page, built and checked, not a chapter of the manual.
not_in_nav: |
  /issue18-notes.md
nav:
  - Home: index.md
  - Operating the cell: operator.md
  - Configuration: configuration.md
  - Connecting the trackers: trackers.md
  - Connecting the real RX90: real-arm.md
  - Sessions: sessions.md
  - The wire protocols: protocols.md
  - The arm, motion and teleoperation: motion.md
  - The cell's scene: scene.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
  - ROS 2: ros2.md
  - Security: security.md
  - Troubleshooting: troubleshooting.md
