site_name: sonarfollow
site_description: A simulated robot that follows another robot with two ultrasonic sonars, from Gymnasium env to Arduino Uno firmware.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: false
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2

# the generator scripts and their data are not pages
exclude_docs: |
  gen_readme.py
  results/

validation:
  omitted_files: info
  absolute_links: info
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Install and run: install.md
  - The simulated world: world.md
  - Training: training.md
  - Evaluation: evaluation.md
  - Evaluation v2 (generated): evaluation_v2.md
  - "Export: int8 and QAT": export.md
  - Firmware: firmware.md
  - Telemetry: telemetry.md
  - Architecture: architecture.md
  - Observation inputs (generated): reference/inputs.md
  - Scenarios (generated): reference/scenarios.md
  - Reliability and security: reliability.md
  - Benchmarks: performance.md
  - Experiments:
      - History: experiments/index.md
      - Physics fixes (generated): experiments/physics-fixes.md
      - Shipped policy report: experiments/shipped-policy/report.md
  - API reference:
      - api/index.md
      - sonarfollow.envs.sonar_follow: api/envs.sonar_follow.md
      - sonarfollow.envs.world: api/envs.world.md
      - sonarfollow.envs.config: api/envs.config.md
      - sonarfollow.envs.batch: api/envs.batch.md
      - sonarfollow.agents.s_path: api/agents.s_path.md
      - sonarfollow.agents.registry: api/agents.registry.md
      - sonarfollow.evaluation.evaluate: api/evaluation.evaluate.md
      - sonarfollow.evaluation.score: api/evaluation.score.md
      - sonarfollow.export.quantize: api/export.quantize.md
      - sonarfollow.export.export: api/export.export.md
      - sonarfollow.contract.board: api/contract.board.md
      - sonarfollow.contract.features: api/contract.features.md
      - sonarfollow.codegen.headers: api/codegen.headers.md
