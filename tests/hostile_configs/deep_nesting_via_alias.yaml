# Each part is 20 deep; the alias puts one inside the other: 40 levels.
name: deep
shared: &deep [[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]
plant: [[[[[[[[[[[[[[[[[[[[*deep]]]]]]]]]]]]]]]]]]]]
