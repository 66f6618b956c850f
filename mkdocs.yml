# The docs site: `.venv/bin/mkdocs build --strict` (CI builds it into a temporary directory) or `mkdocs serve`.
# The pages are Markdown under docs/; the API pages are `::: module` blocks that mkdocstrings renders from the
# docstrings (read statically by griffe: nothing is imported, so the build needs neither jax nor torch).
site_name: cacto
site_description: Trajectory-optimization-guided reinforcement learning (CACTO, CACTO-SL, CACTO-BIC)
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
# docs/make_renders.py regenerates the PNGs; it is not a page
exclude_docs: |
  *.py
markdown_extensions:
  - toc:
      permalink: true
validation:
  links:
    not_found: warn
    anchors: warn
nav:
  - Home: index.md
  - Tasks and environments: envs.md
  - Goal-conditioned views: goal_envs.md
  - The CACTO algorithms: algorithm.md
  - Trajectory optimization: trajopt.md
  - TorchRL: torchrl.md
  - AlienGO: aliengo.md
  - Benchmarks: benchmarks.md
  # a link to the generated ../leaderboard.md (never edited by hand)
  - Leaderboard: leaderboard.md
  - API reference:
      - cacto_envs: api/envs.md
      - cacto_envs.adapters: api/adapters.md
      - cacto_envs.tasks: api/tasks.md
      - cacto_envs.tasks.aliengo: api/aliengo_envs.md
      - Rendering: api/render.md
      - cacto_algo: api/algo.md
      - Learning: api/learning.md
      - Evaluation: api/evaluation.md
      - cacto_algo.trajopt: api/trajopt.md
      - cacto_algo.torchrl: api/torchrl.md
      - cacto_algo.cat: api/cat.md
      - cacto_algo.aliengo: api/aliengo.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # Our docstrings group arguments ("low, high: ...") and name shapes in the argument lines, which
            # griffe's Google parser reports as warnings; strict mode would turn them into failures. Broken
            # cross-references in the pages still fail the build (autorefs, link validation above).
            docstring_options:
              warnings: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: public
            show_signature_annotations: true
            separate_signature: true
