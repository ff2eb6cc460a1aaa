site_name: avgm-arms
site_description: Cooperative multi-arm lifting (MuJoCo) and grid-world tasks for AVGM and value-decomposition MARL
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            members_order: source
            docstring_style: google
            show_if_no_docstring: false
            heading_level: 2
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tasks:
      - Co-lift (MuJoCo): colift.md
      - Grid tasks (MAgent2): grid.md
  - Algorithms:
      - Overview: algorithms/index.md
      - AVGM: algorithms/avgm.md
      - IQL: algorithms/iql.md
      - VDN: algorithms/vdn.md
      - QMIX: algorithms/qmix.md
      - OW-QMIX and CW-QMIX: algorithms/wqmix.md
      - QPLEX: algorithms/qplex.md
      - QTRAN: algorithms/qtran.md
      - MAVEN: algorithms/maven.md
      - QPD: algorithms/qpd.md
      - Shapley counterfactual credits: algorithms/shapley.md
  - Training and sweeps: training.md
  - Comparing runs: compare.md
  - Recordings: recordings.md
  - Speed: speed.md
  - Other frameworks: frameworks.md
  - Results:
      - Summary: results/index.md
      - 'The paper''s claims, one by one': results/claims.md
      - 'The paper''s analyses: credit, interpretability, scale (2026-12-23)': results/2026-12-23-analysis.md
      - 'The grid beside the physics (2026-12-23)': results/2026-12-23-grid-map.md
      - 'Co-lift map: penalty and team size (2026-12-18)': results/2026-12-18-colift-map.md
      - 'Eq. 5 measured (2026-12-18)': results/2026-12-18-eq5-measured.md
      - 'The paper''s comparison set (2026-12-18)': results/2026-12-18-paper-comparison-set.md
      - 'Grid lift, three updates per episode (2026-12-17)': results/2026-12-17-grid-three-updates.md
      - 'Grid lift, late fall and gamma 0.9 (2026-12-16)': results/2026-12-16-grid-gamma.md
      - 'Grid lift, two updates per episode (2026-12-15)': results/2026-12-15-grid-two-updates.md
      - 'Grid lift baselines, seeds 1 and 2 (2026-12-15)': results/2026-12-15-grid-baselines-seeds-1-2.md
      - 'Defaults separate + all (2026-12-15)': results/2026-12-15-defaults-separate-all.md
      - 'Grid lift options (2026-12-15)': results/2026-12-15-grid-options.md
      - 'Grid lift P = 0, policy on every action (2026-12-15)': results/2026-12-15-grid-p0-policy-all.md
      - 'alone_td off (2026-12-15)': results/2026-12-15-alone-td-off.md
      - 'AVGM at three or more agents (2026-12-15)': results/2026-12-15-three-or-more-agents.md
      - 'Earlier results (2026-12-12)': results/2026-12-12-earlier.md
      - 'Grid lift next to co-lift (2026-12-12)': results/2026-12-12-grid-vs-colift.md
  - Python API: api.md
  - Project layout: layout.md
