extends: chain_09.yaml
name: chain-8
