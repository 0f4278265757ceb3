format: lde-native
format_version: 1
name: "tiny"
domain: "source"
bev_range: {x_min: -51.2, x_max: 51.2, y_min: -51.2, y_max: 51.2}
attributes: {}
splits:
  test:
    sequences: ["s0"]
frames:
  - {sequence: "s0", index: 0}
  - {sequence: "s0", index: 1}
