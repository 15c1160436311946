extends: chain_04.yaml
name: chain-3
