# Expected outcome of each hostile configuration in tests/hostile_configs/,
# for the reader's own failure kinds (runtime/yamlsafe.py).  Format: see
# tests/hostile_configs/README.md.  Every file directly in tests/hostile_configs/
# must be named by at least one entry of some expected/*.yaml.

# --- encoding ------------------------------------------------------------------
- file: non_utf8_latin1.yaml
  exit: 2
  message: "not UTF-8: byte 0xe9 at byte offset 61"
  where: "non_utf8_latin1.yaml:2:10:"
- file: non_utf8_mid_file.yaml
  exit: 2
  message: "not UTF-8"
  where: "non_utf8_mid_file.yaml:5:"
- file: utf16_bom.yaml
  exit: 2
  message: "UTF-16 text"
- file: utf32_bom.yaml
  exit: 2
  message: "UTF-32 text"
- file: utf8_encoded_surrogate.yaml
  exit: 2
  message: "not UTF-8"
- file: overlong_utf8.yaml
  exit: 2
  message: "not UTF-8: byte 0xc0"
- file: nul_byte.yaml
  exit: 2
  message: "#x0000 is not allowed"
  where: "nul_byte.yaml:3:"
- file: control_character.yaml
  exit: 2
  message: "#x001b is not allowed"

# --- nesting -------------------------------------------------------------------
- file: deep_nesting_flow.yaml
  exit: 2
  message: "nested deeper than 32 levels"
  key: "plant[0][0]"
- file: deep_nesting_block.yaml
  exit: 2
  message: "nested deeper than 32 levels"
  key: "level0.level1"
- file: deep_nesting_via_alias.yaml
  exit: 2
  message: "nested deeper than 32 levels (through an alias)"
- file: deep_nesting_10000.yaml
  exit: 2
  message: "nested deeper than 32 levels"
  key: "plant.a.a"

# --- duplicate and odd keys ----------------------------------------------------
- file: duplicate_key_top.yaml
  exit: 2
  message: "duplicate key (first at line 2)"
  key: plant
  where: "duplicate_key_top.yaml:6:1:"
- file: duplicate_key_nested.yaml
  exit: 2
  message: "duplicate key (first at line 4)"
  key: controllers.arcnn.k1
- file: duplicate_key_flow.yaml
  exit: 2
  message: "duplicate key"
  key: supervisor.sensor_timeout_s
- file: duplicate_key_quoted.yaml
  exit: 2
  message: "duplicate key (first at line 5)"
  key: controllers.pid.kp
- file: duplicate_key_in_list_item.yaml
  exit: 2
  message: "duplicate key"
  key: "controllers.arcnn.network.centres[0].x"
- file: complex_key.yaml
  exit: 2
  message: "a key must be a plain value"
  key: plant

# --- aliases -------------------------------------------------------------------
- file: billion_laughs.yaml
  exit: 2
  message: "expands to more than 20000 values"
  key: lol4
- file: billion_laughs_in_value.yaml
  exit: 2
  message: "expands to more than 20000 values"
  key: "name[4]"
- file: billion_laughs_mappings.yaml
  exit: 2
  message: "expands to more than 20000 values"
- file: recursive_alias.yaml
  exit: 2
  message: "recursive structure"
  key: plant.self
- file: recursive_alias_list.yaml
  exit: 2
  message: "recursive structure"
  key: "trajectory[2]"
- file: too_many_aliases.yaml
  exit: 2
  message: "more than 100 aliases"
- file: merge_key.yaml
  exit: 2
  message: "merge keys (<<) are not supported"
  key: controllers.arcnn
- file: undefined_alias.yaml
  exit: 2
  message: "undefined alias"
  where: "undefined_alias.yaml:3:"

# --- empty and top level -------------------------------------------------------
- file: empty.yaml
  exit: 2
  message: "empty configuration"
- file: comments_only.yaml
  exit: 2
  message: "empty configuration"
- file: whitespace_only.yaml
  exit: 2
  message: "empty configuration"
- file: null_document.yaml
  exit: 2
  message: "empty configuration"
- file: explicit_document_empty.yaml
  exit: 2
  message: "empty configuration"
- file: top_level_list.yaml
  exit: 2
  message: "top level must be a mapping (key: value), got a list"
- file: top_level_scalar.yaml
  exit: 2
  message: "top level must be a mapping"
- file: top_level_number.yaml
  exit: 2
  message: "got an integer"

# --- YAML syntax: one line FILE:LINE:COL: problem ------------------------------
- file: syntax_unclosed_flow.yaml
  exit: 2
  message: "expected ',' or ']'"
  where: "syntax_unclosed_flow.yaml:4:"
- file: syntax_bad_indent.yaml
  exit: 2
  message: "(while parsing a block mapping at line 1)"
  where: "syntax_bad_indent.yaml:4:"
- file: syntax_mapping_in_scalar.yaml
  exit: 2
  message: "mapping values are not allowed"
  where: "syntax_mapping_in_scalar.yaml:3:"
- file: syntax_tab_indent.yaml
  exit: 2
  message: "cannot start any token"
  where: "syntax_tab_indent.yaml:3:1:"
- file: syntax_unterminated_string.yaml
  exit: 2
  message: "end of stream"
- file: multi_document.yaml
  exit: 2
  message: "expected a single document"
- file: unknown_tag.yaml
  exit: 2
  message: "could not determine a constructor"
- file: local_tag.yaml
  exit: 2
  message: "could not determine a constructor for the tag '!include'"
- file: long_number.yaml
  exit: 2
  message: "a number of 3001 characters"
- file: huge_integer.yaml
  exit: 2
  message: "a number of 4000 characters"

# --- values the schema quotes short (every line is checked for length) ---------
- file: long_string_value.yaml
  exit: 2
  message: "is not one of ['none', 'force', 'input']"
  key: controllers.arcnn.network.channel
- file: long_unknown_key.yaml
  exit: 2
  message: "unknown key"
  key: "plant.massmassmassmassmassmassmassmassmassmas…"
- file: key_with_newline.yaml
  exit: 2
  message: "unknown key"
- file: list_for_string.yaml
  exit: 2
  message: "expected a string"
  key: name

# --- extends -------------------------------------------------------------------
- file: extends_cycle_a.yaml
  exit: 2
  message: "cycle: extends_cycle_a.yaml -> bases/cycle_b.yaml -> extends_cycle_a.yaml"
  key: extends
- file: extends_self.yaml
  exit: 2
  message: "cycle"
  key: extends
- file: extends_missing.yaml
  exit: 2
  message: "cannot read bases/no-such-file.yaml: No such file or directory"
  key: extends
  where: "extends_missing.yaml:"
- file: extends_too_deep.yaml
  exit: 2
  message: "more than 8 levels of extends"
  key: extends
- file: extends_not_a_name.yaml
  exit: 2
  message: "expected a file name or a list of file names, got a mapping"
  key: extends
- file: extends_null.yaml
  exit: 2
  message: "got null"
  key: extends
- file: extends_dev_zero.yaml
  exit: 2
  message: "/dev/zero: is a character device"
- file: extends_directory.yaml
  exit: 2
  message: "is a directory"
- file: extends_base_syntax_error.yaml
  exit: 2
  message: "expected ',' or ']'"
  where: "bases/syntax_error.yaml:3:"
- file: extends_empty_base.yaml
  exit: 2
  message: "empty configuration"
  where: "bases/empty.yaml"
- file: extends_base_duplicate_key.yaml
  exit: 2
  message: "duplicate key"
  key: plant.mass_kg
  where: "bases/duplicate.yaml:3:"
- file: extends_fan_out.yaml
  exit: 2
  message: "40 files; at most 32"
  key: extends
- file: extends_nested_key.yaml
  exit: 2
  message: "unknown key"
  key: plant.extends

# --- --set on a valid configuration --------------------------------------------
- file: set_target.yaml
  args: [--set, plant.mass_kg]
  exit: 2
  message: "missing '='"
- file: set_target.yaml
  args: [--set, "=5"]
  exit: 2
  message: "empty key"
- file: set_target.yaml
  args: [--set, "plant..mass_kg=1"]
  exit: 2
  message: "empty or padded component"
- file: set_target.yaml
  args: [--set, ".plant=1"]
  exit: 2
  message: "empty or padded component"
- file: set_target.yaml
  args: [--set, "name.x=1"]
  exit: 2
  message: "cannot set inside name: it is a string, not a mapping"
  key: name.x
- file: set_target.yaml
  args: [--set, "controllers.arcnn.theta_init.x=1"]
  exit: 2
  message: "it is a list, not a mapping"
  key: controllers.arcnn.theta_init.x
- file: set_target.yaml
  args: [--set, "plant.mass_kg=[1,"]
  exit: 2
  message: "node content"
- file: set_target.yaml
  args: [--set, "plant.mas_kg=60"]
  exit: 2
  message: "unknown key; did you mean 'mass_kg'?"
  key: plant.mas_kg
- file: set_target.yaml
  args: [--set, "loop.period_s=5"]
  exit: 2
  message: "allowed [1e-05, 1.0]"
  key: loop.period_s
- file: set_target.yaml
  args: [--set, "extends=other.yaml"]
  exit: 2
  message: "cannot be set from the command line"
  key: extends
- file: set_target.yaml
  args: [--set, "plant={mass_kg: 1, mass_kg: 2}"]
  exit: 2
  message: "duplicate key"
  key: plant.mass_kg
- file: set_target.yaml
  args: [--set, "plant.mass_kg=!!python/name:os.system"]
  exit: 2
  message: "could not determine a constructor"
- file: set_target.yaml
  args: [--set, "controllers.arcnn.network.grid=[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]"]
  exit: 2
  message: "nested deeper than 32 levels"
  key: "controllers.arcnn.network.grid[0][0]"
- file: set_target.yaml
  args: [--set, "plant.mass_kg=60", --set, "plant.mass_kg=-1"]
  exit: 2
  message: "out of range"
  key: plant.mass_kg
- file: set_target.yaml
  args: [--set, "plant.mass_kg="]
  exit: 2
  message: "expected a number, got None"
  key: plant.mass_kg

# --- made at test time (see GENERATORS in tests/test_yamlsafe.py) ---------------
- generate: fifo
  exit: 2
  message: "is a FIFO; a configuration must be a regular file"
- generate: dev_zero
  exit: 2
  message: "is a character device"
- generate: symlink_to_dev_zero
  exit: 2
  message: "is a character device"
- generate: directory
  exit: 2
  message: "is a directory"
- generate: missing
  exit: 2
  message: "cannot read: No such file or directory"
- generate: sparse_50_mib
  exit: 2
  message: "52428800 bytes, over the limit of 1048576 bytes"
- generate: one_byte_over_1_mib
  exit: 2
  message: "1048577 bytes, over the limit of 1048576 bytes"
- generate: set_value_over_64_kib
  exit: 2
  message: "value over the limit of 65536 bytes"
  key: name
