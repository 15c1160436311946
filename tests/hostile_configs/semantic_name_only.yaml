# A name and nothing else: as above.
name: nothing-else
