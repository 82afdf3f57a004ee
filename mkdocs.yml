# The documentation site: `make docs` builds it into site/ with `mkdocs build --strict`
# (every warning is an error); `.venv/bin/mkdocs serve` previews it. tests/test_docs.py
# builds it too, runs every Python block of the pages and the README, and looks at the
# front page and the environment card in headless Chromium.
site_name: cone-env
site_description: >-
  Multi-attacker single-defender target defense in conical environments: a PettingZoo and
  Gymnasium environment, the paper's analytic policies, its theory, and learned challengers.
copyright: MIT licence; the game is Pourghorban & Maity's (see Citing)
docs_dir: docs
site_dir: site
use_directory_urls: false

# helpers of the build, not pages
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/cli_help.py

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - navigation.footer
    - search.highlight
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
      accent: red
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      primary: indigo
      accent: red
      toggle:
        icon: material/brightness-4
        name: light mode
  font: false  # no font downloads: the system's fonts

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences
  # CITATION.cff and CHANGELOG.md live at the root; the citing page includes them
  - pymdownx.snippets:
      base_path: [!relative $config_dir]
      check_paths: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings are reST: sphinx-style fields, roles and tables (the
            # extension turns roles, literal blocks and tables into Markdown)
            docstring_style: sphinx
            extensions:
              - docs/hooks/griffe_cone.py:ConeEnvDocs
            members_order: source
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 1
            filters: ["!^_"]

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Environment:
      - The environment card: environment.md
      - Gymnasium and SB3: gymnasium.md
      - Rules and parameters: rules.md
      - "Game options: the paper's future work": variants.md
      - Policies: policies.md
      - Gallery: gallery.md
  - Tools:
      - cone-eval: cli.md
      - Sweeps on Ray: sweeps.md
      - Training: training.md
      - Self-play on RLlib: selfplay.md
  - Results:
      - Paper vs ours: results.md
      - The paper's report (generated): paper/REPORT.md
      - Theory: theory.md
      - Performance: performance.md
      - Reliability: reliability.md
  - API reference:
      - cone_env: api/cone_env.md
      - cone_env.params: api/params.md
      - cone_env.pz_env: api/pz_env.md
      - cone_env.gym_env: api/gym_env.md
      - cone_env.gym_vector: api/gym_vector.md
      - cone_env.vec_env: api/vec_env.md
      - cone_env.policy: api/policy.md
      - cone_env.registry: api/registry.md
      - cone_env.evaluate: api/evaluate.md
      - cone_env.diagnostics: api/diagnostics.md
      - cone_env.stats: api/stats.md
      - cone_env.theory: api/theory.md
      - cone_env.agents: api/agents.md
      - cone_env.baselines: api/baselines.md
  - Citing and changes: citing.md
