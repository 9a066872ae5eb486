"""Configuration: default YAML files, their schemas, and the one loader that validates them."""
