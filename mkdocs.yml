site_name: safeteleop
site_description: Safe and stable haptic teleoperation of UAVs (Zhang & Tron, arXiv 2103.11916).
docs_dir: docs
strict: true
exclude_docs: |
  hooks.py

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

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The paper reproduced: reproduce.md
  - Fly it live: live.md
  - MuJoCo quadrotor: mujoco.md
  - ROS 1 and ROS 2: ros.md
  - Stability:
      - The stability study: stability.md
      - Stability sweep report: study/report.md
      - Network sweep report: network/report.md
  - Haptic shared autonomy:
      - Overview and results: shared-autonomy.md
      - Theory: theory/shared_autonomy.md
  - Run a user study: user-study.md
  - Benchmarks: benchmarks.md
  - Tests: testing.md
  - Architecture: architecture.md
  - Reference:
      - API: reference/api.md
      - Configuration: reference/configuration.md
  - Changelog: changelog.md
  - Contributing: contributing.md

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/hooks.py:RolesAsCode
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
