# 11 files in one extends chain: over the limit of 8 levels.
extends: bases/chain_00.yaml
name: deep
