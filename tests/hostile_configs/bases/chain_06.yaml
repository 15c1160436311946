extends: chain_07.yaml
name: chain-6
