extends: extends_self.yaml
name: self
