# Mappings instead of lists: 4^12 once expanded.
name: laughs
m0: &m0 {a: lol, b: lol, c: lol, d: lol}
m1: &m1 {a: *m0, b: *m0, c: *m0, d: *m0}
m2: &m2 {a: *m1, b: *m1, c: *m1, d: *m1}
m3: &m3 {a: *m2, b: *m2, c: *m2, d: *m2}
m4: &m4 {a: *m3, b: *m3, c: *m3, d: *m3}
m5: &m5 {a: *m4, b: *m4, c: *m4, d: *m4}
m6: &m6 {a: *m5, b: *m5, c: *m5, d: *m5}
m7: &m7 {a: *m6, b: *m6, c: *m6, d: *m6}
m8: &m8 {a: *m7, b: *m7, c: *m7, d: *m7}
m9: &m9 {a: *m8, b: *m8, c: *m8, d: *m8}
m10: &m10 {a: *m9, b: *m9, c: *m9, d: *m9}
m11: &m11 {a: *m10, b: *m10, c: *m10, d: *m10}
controllers: {arcnn: {network: {grid: *m11}}}
