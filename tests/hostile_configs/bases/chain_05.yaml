extends: chain_06.yaml
name: chain-5
