site_name: tsc
site_description: Shared control with black-box agents and oracle queries, on TorchRL
docs_dir: docs
strict: true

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

# docs/hooks/options.py writes reference/configuration.md from conf/ and the config
# schemas at build time; the hook itself is not a page
hooks:
  - docs/hooks/options.py
exclude_docs: |
  hooks/

plugins:
  - search
  - markdown-exec  # torchrl.md's examples run when the site is built, their output shown below them
  - mkdocstrings:
      handlers:
        python:
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            docstring_style: google
            merge_init_into_class: true
            show_if_no_docstring: true
            filters: ["!^_"]
            heading_level: 2
            docstring_section_style: table
            show_signature_annotations: true
            separate_signature: true
            extensions:
              - docs/hooks/griffe_tsc.py:TscDocstrings  # parameter tables, cross-references, no attribute lines

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Overview: index.md
  - Install: install.md
  - Running experiments: running.md
  - The model: model.md
  - Domains:
      - Lunar Lander: lunar.md
      - Lane changes (highway-env): highway.md
  - People in the loop: people.md
  - Several oracles: oracles.md
  - Sweeps, report, rollouts: sweeps.md
  - tsc in your own TorchRL code: torchrl.md
  - Configuration reference: reference/configuration.md
  - Extending tsc:
      - Adding a scenario: scenarios.md
      - Adding a domain: domains.md
      - Adding a learner: learners.md
      - Adding a gate: gates.md
      - Adding an oracle: adding_oracles.md
  - Results:
      - The paper's targets and ours: paper.md
      - Results in detail: results/README.md
      - Several oracles, results: results/oracles/README.md
      - Lane changes, results: results/highway/README.md
      - Lane changes, learned: results/highway_learned/README.md
      - What every query buys: results/tradeoff/README.md
  - Reproducibility: reproducibility.md
  - Safety: safety.md
  - Performance: performance.md
  - API:
      - api/index.md
      - tsc.api: api/api.md
      - tsc.experiment: api/experiment.md
      - tsc.config: api/config.md
      - tsc.core: api/core.md
      - tsc.trainer: api/trainer.md
      - tsc.engines: api/engines.md
      - tsc.learners: api/learners.md
      - tsc.learners.network: api/learners_network.md
      - tsc.domains: api/domains.md
      - tsc.scenarios: api/scenarios.md
      - tsc.plugins: api/plugins.md
      - tsc.runs: api/runs.md
      - tsc.gates: api/gates.md
      - tsc.gates.rl: api/rl_gate.md
      - tsc.oracles: api/oracles.md
      - tsc.oracles.panel: api/panel.md
      - tsc.envs.automata: api/envs_automata.md
      - tsc.envs.lunar: api/envs_lunar.md
      - tsc.envs.episodes: api/envs_episodes.md
      - tsc.envs.highway: api/envs_highway.md
      - tsc.envs.oracle: api/envs_oracle.md
      - tsc.rng: api/rng.md
      - tsc.checkpoint: api/checkpoint.md
      - tsc.rollouts: api/rollouts.md
