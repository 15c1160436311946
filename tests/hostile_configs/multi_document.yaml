name: rig
---
name: other
