"""`pipelines/rig_emulated.toml` in its tiny form, twice (`tiny_recipes.py`: one file a recipe,
so that the recipes spread over the workers)."""

from tiny_recipes import runs_tiny_and_a_second_run_reuses_every_stage


def test_rig_emulated_runs_tiny_and_a_second_run_reuses_every_stage(tmp_path):
    runs_tiny_and_a_second_run_reuses_every_stage("rig_emulated", tmp_path)
