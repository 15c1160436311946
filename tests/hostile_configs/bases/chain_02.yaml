extends: chain_03.yaml
name: chain-2
