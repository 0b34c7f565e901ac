"""Workflow settings resolved from the config: the FMNet baseline's schedule and the basis sizes."""

from surfmnet.workflow.settings import capped_steps


def test_the_fmnet_cap_shortens_a_longer_preset_and_keeps_the_rest():
    preset = {"name": "cpu", "n_steps": 8000, "lr": 1e-3, "max_seconds": None}
    schedule = capped_steps(preset, 2000)
    assert schedule == {"name": "cpu", "n_steps": 2000, "lr": 1e-3, "max_seconds": None}
    assert preset["n_steps"] == 8000  # the preset itself is not changed


def test_a_shorter_preset_or_no_cap_keeps_the_preset():
    assert capped_steps({"n_steps": 250}, 2000) == {"n_steps": 250}
    assert capped_steps({"n_steps": 10, "max_seconds": 300}, None) == {"n_steps": 10, "max_seconds": 300}


def test_the_fmnet_schedule_drops_restarts_that_its_cap_could_not_hold():
    assert capped_steps({"n_steps": 900, "restarts": 3, "restart_steps": 100}, 50) == {"n_steps": 50}


def _config(**evaluate):
    return {"model": {"k_eig": 120, "diffusion_k": 128},
            "evaluate": {"fmap_k": None, "zoomout": {"k_final": 120}, **evaluate},
            "studies": {"k_values": [20, 150]}}


def test_basis_sizes_take_the_network_k_from_the_run_record():
    from surfmnet.specs import RunSpec
    from surfmnet.workflow.settings import basis_sizes

    config = _config()
    run = RunSpec.from_config(config["model"], {"name": "cpu", "k_eig": 30})
    sizes = basis_sizes(config, run, 150)
    assert sizes == {"stored": 150, "model": 30, "fmap": 30, "zoomout": 120}
    assert basis_sizes(_config(fmap_k=100), run, 110)["zoomout"] == 110  # clamped to what is stored
    diffusion = RunSpec.from_config({**config["model"], "k_eig": 80}, {"name": "diffusion_cpu"})
    sizes = basis_sizes(config, run, 150, diffusion=diffusion, studies=True)
    assert (sizes["diffusion_fmap"], sizes["diffusion"], sizes["studies"]) == (80, 128, 150)


def test_a_basis_larger_than_stored_names_both_keys():
    import pytest

    from surfmnet.errors import ConfigError
    from surfmnet.specs import RunSpec
    from surfmnet.workflow.settings import basis_sizes

    config = _config()
    run = RunSpec.from_config(config["model"], {"name": "cpu", "k_eig": 60})
    with pytest.raises(ConfigError, match=r"preset 'cpu'.* = 60 .* 50 .*faust.*datasets\.faust\.preprocess\.k_eig"):
        basis_sizes(config, run, 50, "faust")
    with pytest.raises(ConfigError, match=r"diffusion\.model\.diffusion_k = 128"):
        basis_sizes(config, RunSpec.from_config(config["model"], {"name": "cpu", "k_eig": 30}), 120,
                    diffusion=RunSpec.from_config(config["model"], {"name": "d", "k_eig": 80}))
    with pytest.raises(ConfigError, match=r"studies\.k_values = 150"):
        basis_sizes(config, RunSpec.from_config(config["model"], {"name": "cpu", "k_eig": 30}), 120, studies=True)


def test_only_the_diffusion_study_variants_may_train_on_decimated_copies():
    from pathlib import Path

    import pytest
    import yaml

    from surfmnet.errors import ConfigError
    from surfmnet.workflow.settings import check_config

    config = yaml.safe_load((Path(__file__).parents[1] / "config" / "config.yaml").read_text())
    check_config(config)  # the shipped config: its diffusion arms set train_vertices
    config["studies"]["schedule"]["variants"]["as_preset"]["train_vertices"] = 2500
    with pytest.raises(ConfigError, match=r"studies\.schedule\.variants\.as_preset\.train_vertices: only the diffusion"):
        check_config(config)
