site_name: UNIMASK-M in the loop
site_description: A masked autoencoder for human motion, and a MuJoCo testbed that measures what its predictions are worth in closed loop.
docs_dir: docs
exclude_docs: |
  tools/
  examples/
  results/
nav:
  - Getting started: index.md
  - Concepts: concepts.md
  - Guides:
      - Add a predictor: guides/predictor.md
      - Add a robot: guides/robot.md
      - Add a robot policy: guides/policy.md
      - Add a scenario: guides/scenario.md
      - Run a sweep on a cluster: guides/cluster.md
      - Train on your own data: guides/training.md
      - Train a policy with RL: guides/rl.md
  - Scenario reference: scenarios.md
  - Bad input: bad-input.md
  - Results: results.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
validation:
  anchors: warn
