name: í €
