extends: chain_05.yaml
name: chain-4
