extends: chain_08.yaml
name: chain-7
