site_name: fisher-field-planner
site_description: Perception-aware motion planning with Fisher information fields
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
exclude_docs: |
  gen_benchmark_pages.py
  __pycache__/
hooks:
  - docs/gen_benchmark_pages.py
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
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
            allow_inspection: false
            force_inspection: false
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
nav:
  - Home: index.md
  - User guide:
      - Getting started: guide/getting-started.md
      - Concepts and conventions: guide/concepts.md
      - Scenarios and the CLI: guide/scenarios.md
      - Scenario reference (scenes/README.md): guide/scenes-reference.md
      - Scenario schema contract: scenario_schema.md
      - Planning: guide/planning.md
      - Trajectory optimization: guide/trajectory.md
      - Localization: guide/localization.md
      - Your own map: guide/own-map.md
      - "Walkthrough: your own map, mesh to view": guide/own-map-walkthrough.md
      - "Low-level API: your own checker and metric": guide/low_level_api.md
      - Tiled fields: guide/tiled-fields.md
      - Dask clusters: guide/cluster.md
      - 3D view: guide/view.md
      - Export (TUM, EuRoC, ROS 2 bags; LAS in): guide/export.md
  - API reference:
      - Overview: api/index.md
      - field: api/field.md
      - field.InformationField: api/information-field.md
      - scenes: api/scenes.md
      - planner: api/planner.md
      - planner.api: api/planner-api.md
      - planner.trajectory.optimize: api/planner-trajectory.md
  - Benchmarks:
      - Overview: benchmarks/index.md
      - Field vs point cloud: benchmarks/field_vs_pointcloud.md
      - Identical output: benchmarks/identical_output.md
      - Metric validity: benchmarks/metric_validity.md
      - Occlusion in the build: benchmarks/occlusion_build.md
      - Planning and localization: benchmarks/planning.md
      - Planner backends: benchmarks/planner_backends.md
      - Real map: benchmarks/real_map.md
      - Real localizer: benchmarks/localizer.md
      - Field models vs the real localizer: benchmarks/localizer_models.md
      - Renderer: benchmarks/render.md
      - Cost of the non-negative visibility: benchmarks/nonnegative_cost.md
      - Scale: benchmarks/scale.md
      - Growth with the site: benchmarks/growth.md
      - Site plan: benchmarks/site_plan.md
      - RRT* throughput: benchmarks/rrt_throughput.md
      - Cold start: benchmarks/cold_start.md
      - Trajectory optimization: benchmarks/trajectory.md
      - Visibility accuracy: benchmarks/visibility_accuracy.md
  - Reliability: reliability.md
  - Known limitations: limitations.md
  - Development and layout: development.md
  - Changelog: changelog.md
