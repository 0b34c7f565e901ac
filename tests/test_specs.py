"""Run records: the preprocessing record's defaults are the schema's, and a cache's recorded
parameters read back into the record its descriptors were computed with."""


import pytest
from helpers import schema_defaults

from surfmnet.cache import read_h5
from surfmnet.specs import EvaluationSpec, PreprocessSpec


def _section_defaults(name: str) -> dict:
    """A config section as the workflow sees it with nothing set (the schema's defaults)."""
    return schema_defaults()[name]


def _preprocess_defaults() -> dict:
    return _section_defaults("preprocess")


def test_preprocess_record_defaults_are_the_schema_defaults():
    assert PreprocessSpec.from_config(_preprocess_defaults()) == PreprocessSpec()


def test_a_partial_section_keeps_the_other_fields_at_their_defaults():
    spec = PreprocessSpec.from_config({"shot": {"radius": 0.12, "n_bins": 9}})
    assert (spec.shot_radius, spec.shot_bins) == (0.12, 9)
    assert spec.k == PreprocessSpec().k and spec.wks_energies == PreprocessSpec().wks_energies


def test_a_cache_records_the_spec_it_was_built_with(dataset):
    """The fixture dataset's caches were built with shot_radius 0.15 and 40 eigenpairs: the record
    read back from a cache (as ``surfmnet match`` reads its model's) says so."""
    _, caches, _ = dataset
    cache = next(iter(caches.values()))
    _, attrs = read_h5(cache, [])
    spec = PreprocessSpec.from_params(attrs["params"])
    assert spec.shot_radius == 0.15 and spec.k == 40
    assert spec.descriptor_params() == {"shot_radius": 0.15, "shot_bins": 11, "wks_energies": 100, "hks_times": 16}
    assert PreprocessSpec.from_params({"unknown": 1, "shot_bins": 7}) == PreprocessSpec(shot_bins=7)


def test_evaluation_record_defaults_are_the_schema_defaults():
    """The record's defaults (what ``surfmnet match`` and the benchmarks start from) are the schema's,
    the resolved basis sizes being the schema's own values (no stored basis clamps them here)."""
    section = _section_defaults("evaluate")
    spec = EvaluationSpec.from_config(section, fmap_k=section["fmap_k"], zoomout_k=section["zoomout"]["k_final"],
                                      seed=0)
    assert spec == EvaluationSpec()


def test_the_evaluation_record_takes_its_basis_sizes_resolved():
    """fmap_k and zoomout_k have one resolution (settings.basis_sizes); the record does not fall back."""
    with pytest.raises(TypeError, match="fmap_k"):
        EvaluationSpec.from_config(_section_defaults("evaluate"), zoomout_k=80, seed=0)


def test_resolved_fields_override_the_section():
    spec = EvaluationSpec.from_config(_section_defaults("evaluate"), fmap_k=30, zoomout_k=80, seed=2)
    assert (spec.fmap_k, spec.zoomout_k, spec.seed) == (30, 80, 2)
    assert EvaluationSpec(**spec.as_dict()) == spec  # travels through a rule's params as plain values


def test_nearest_neighbour_precision_is_checked():
    with pytest.raises(ValueError, match="nn_precision"):
        EvaluationSpec(nn_precision="float16")


def test_the_point_map_read_out_is_checked_and_kept_per_backbone():
    spec = EvaluationSpec.from_config({**_section_defaults("evaluate"), "point_map": {"resmlp": "fmap",
                                                                                      "diffusion": "induced"}},
                                      fmap_k=120, zoomout_k=120, seed=0)
    assert (spec.point_map("resmlp"), spec.point_map("diffusion")) == ("fmap", "induced")
    assert EvaluationSpec(**spec.as_dict()) == spec
    with pytest.raises(ValueError, match="point_map of the diffusion backbone"):
        EvaluationSpec(point_map_diffusion="soft")


def test_run_record_merges_model_then_preset_then_overrides():
    from surfmnet.specs import RunSpec

    model = {"k_eig": 120, "n_blocks": 7, "activation": "elu"}
    preset = {"name": "cpu", "batch_size": 4, "n_steps": 8000, "lr": 1e-3, "n_samples": 1000, "k_eig": 30,
              "n_blocks": 3}
    run = RunSpec.from_config(model, preset, {"n_blocks": 5}, seed=2, descriptor="wks", device="cpu")
    assert run.k == 30 and run.get("n_blocks") == 5 and run.get("activation") == "elu"
    assert run.preset == "cpu" and "name" not in run.fields and (run.seed, run.descriptor) == (2, "wks")
    assert RunSpec.from_config(model, {"name": "p", "batch_size": 1}).k == 120  # no preset K: the model's
    assert RunSpec.from_dict(run.as_dict()) == run


def test_run_record_splits_into_the_configs_a_training_takes():
    from surfmnet.methods.train_config import configs_from_run
    from surfmnet.specs import RunSpec

    schema_model = _section_defaults("model")
    preset = {"name": "cpu", "batch_size": 4, "n_steps": 80, "lr": 1e-3, "n_samples": 100, "k_eig": 30,
              "lr_schedule": "cosine"}
    model_config, train_config = configs_from_run(RunSpec.from_config(schema_model, preset, seed=3))
    assert (model_config.k_eig, model_config.n_samples, model_config.n_blocks) == (30, 100, schema_model["n_blocks"])
    assert (train_config.n_steps, train_config.lr_schedule, train_config.seed, train_config.preset) == (
        80, "cosine", 3, "cpu")
    with pytest.raises(ValueError, match=r"\['n_step'\].*'cpu'"):
        configs_from_run(RunSpec.from_config(schema_model, preset, {"n_step": 10}))


def test_geodesics_record_defaults_are_the_schema_defaults():
    from surfmnet.specs import GeodesicsSpec

    assert GeodesicsSpec.from_config(_preprocess_defaults()["geodesics"]) == GeodesicsSpec()
    assert GeodesicsSpec().params() == {"method": "hybrid", "subdivisions": 0, "radius": GeodesicsSpec().radius}
    assert GeodesicsSpec(method="heat", subdivisions=1).params() == {"method": "heat", "subdivisions": 1}


def test_run_record_defaults_are_the_train_sections():
    """A run record built without the ``train`` section's values feeds the run the schema's defaults."""
    from surfmnet.specs import RunSpec

    train = _section_defaults("train")
    record = RunSpec(fields={})
    assert (record.seed, record.descriptor, record.device) == (train["seeds"][0], train["descriptor"], train["device"])
