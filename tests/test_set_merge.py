"""A mapping given for a whole section (`--set plant={...}`, a sweep's `fixed: {plant: {...}}`) merges
into the file's section, as an overlay does: it does not put the schema's defaults in place of the rest."""
import json

from runtime.cli import main
from runtime.config.tree import load_config
from runtime.sim.sweep import plan, read_spec


def changed_plant_fields(cfg):
    base = load_config()
    return {k for k in base.plant.__dataclass_fields__ if getattr(base.plant, k) != getattr(cfg.plant, k)}


def test_a_section_given_as_a_mapping_to_set_changes_only_its_keys():
    # the rig's file sets a 10 V valve limit (the schema's default is 0: none); it must stay
    assert load_config().plant.valve_input_limit_v == 10.0
    cfg = load_config(sets=["plant={mass_kg: 50.0}"])
    assert changed_plant_fields(cfg) == {"mass_kg"} and cfg.plant.mass_kg == 50.0


def test_a_sweeps_fixed_section_merges_as_the_dotted_key_does(tmp_path):
    """`fixed: {plant: {mass_kg: 50}}` silently dropped the file's valve limit (the sweep review)."""
    spec = tmp_path / "spec.yaml"
    spec.write_text("controllers: [arcnn]\ncases: [1]\ntransport: direct\n"
                    "fixed: {sim.duration_s: 0.3, sim.steady_start_s: 0.15, plant: {mass_kg: 50.0}}\n"
                    "grid: {controllers.arcnn.k1: [300.0]}\n")
    _, jobs = plan(read_spec(spec))
    assert changed_plant_fields(jobs[0].cfg) == {"mass_kg"}


def test_check_config_shows_the_merged_section(capsys):
    assert main(["check-config", "--set", "plant={mass_kg: 55.0}", "--json"]) == 0
    out = capsys.readouterr().out
    data = json.loads(out)
    plant = data.get("plant") or data.get("config", {}).get("plant")
    assert plant["mass_kg"] == 55.0 and plant["valve_input_limit_v"] == 10.0
