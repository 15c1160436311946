extends: chain_01.yaml
name: chain-0
