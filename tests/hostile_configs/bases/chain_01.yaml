extends: chain_02.yaml
name: chain-1
