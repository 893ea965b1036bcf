# The documentation site: `make docs` builds it, `make lint` builds it with --strict
# (a broken link, a missing anchor or a page left out of the nav fails).
# Offline-friendly: nothing is fetched to build it; the theme's own assets are bundled.
site_name: swarm-gcs
site_description: Ground control for quadrotor swarms over MAVLink, flown with artificial-potential swarm laws.
docs_dir: docs
site_dir: site
strict: true
# Plain .html files: the built site also reads from a file:// path, no server needed.
use_directory_urls: false

theme:
  name: material
  font: false  # no Google Fonts: system fonts, nothing fetched from outside
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

plugins:
  - search

# mermaid.js for the ```mermaid diagrams, shipped with the site: mkdocs-material uses this
# global instead of fetching mermaid from unpkg.com at view time (docs/javascripts/mermaid/README.txt).
extra_javascript:
  - javascripts/mermaid/mermaid.min.js

nav:
  - Home: index.md
  - Commands: commands.md
  - Architecture: architecture.md
  - Flying:
      - SITL: sitl.md
      - Ground station: ground-station.md
      - Autopilots (ArduCopter, PX4): autopilots.md
      - Missions beyond A to B: missions.md
      - Mesh: mesh.md
      - Several hosts: multihost.md
      - REST API: api.md
      - Web console: console.md
      - Metrics: metrics.md
      - Telemetry: telemetry.md
  - Results:
      - Reproducing the paper: reproduction.md
      - Large swarms: large-swarms.md
      - Performance: performance.md
      - Safety, reliability and security: reliability.md
      - Floods beside a flight: flood.md

# Every check a warning, so that strict fails on it (anchors are only "info" by default).
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
