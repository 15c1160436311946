# An overlong encoding of '/' (0xc0 0xaf) is not UTF-8.
name: a¿Øb
