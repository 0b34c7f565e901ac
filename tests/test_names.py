"""Tests of surfmnet.methods.names: the method grammar."""

import pytest

from surfmnet.methods.names import paper_key, parse_method


def test_method_names():
    sub_icp = parse_method("surfmnet_sub_icp")
    assert sub_icp["setting"] == "sub" and sub_icp["refine"] == "icp" and sub_icp["model"] == "surfmnet_sub"
    assert parse_method("surfmnet_all")["refine"] is None
    basic = parse_method("fmap_basic_zo")
    assert basic["model"] is None and basic["optimise"] and basic["refine"] == "zo"
    opt = parse_method("fmap_ours_opt_all")
    assert opt["model"] == "surfmnet_all" and opt["optimise"]
    assert parse_method("fmnet_icp")["model"] == "fmnet"
    for bad in ("surfmnet_most", "fmap_basic_icp_zo", "fmnet_sub"):
        with pytest.raises(ValueError, match="unknown method"):
            parse_method(bad)



def test_tta_suffix_comes_before_the_refinement_and_needs_an_unsupervised_network():
    import re

    from surfmnet.methods.names import METHOD_PATTERN, TTA_BASES, is_method, method_grammar

    assert parse_method("diffusion_sub_tta") == {**parse_method("diffusion_sub"), "tta": True}
    spec = parse_method("surfmnet_all_tta_icp")
    assert spec["tta"] and spec["base"] == "surfmnet_all" and spec["refine"] == "icp" and spec["model"] == "surfmnet_all"
    assert not parse_method("surfmnet_all_icp")["tta"]
    for name in ("diffusion_sub_tta", "surfmnet_all_tta_icp", "surfmnet_sub_tta_zo", "surfmnet_sub"):
        assert re.fullmatch(METHOD_PATTERN, name) and is_method(name), name
    for bad in ("fmap_basic_tta", "fmnet_tta", "fmap_ours_opt_sub_tta", "fmnet_tta_icp"):
        assert not re.fullmatch(METHOD_PATTERN, bad) and not is_method(bad), bad
        with pytest.raises(ValueError, match="cannot take _tta"):
            parse_method(bad)
    with pytest.raises(ValueError, match="before the refinement"):
        parse_method("surfmnet_sub_icp_tta")
    assert set(TTA_BASES) == {"surfmnet_sub", "surfmnet_all", "diffusion_sub", "diffusion_all"}
    assert "_tta" in method_grammar()


def test_a_tta_method_is_no_paper_row():
    from surfmnet.evaluation.report import paper_results

    rows = paper_results()["methods"]
    assert paper_key("surfmnet_sub") in rows and paper_key("fmap_ours_opt_sub") == "fmap_ours_opt"
    for method in ("surfmnet_sub_tta", "surfmnet_sub_tta_icp", "surfmnet_all_tta", "diffusion_sub_tta"):
        assert paper_key(method) not in rows, method


def test_the_config_check_says_why_tta_does_not_apply():
    from surfmnet.errors import ConfigError
    from surfmnet.workflow.settings import check_methods

    check_methods(["surfmnet_sub_tta", "diffusion_all_tta_zo"], "evaluate.methods")
    with pytest.raises(ConfigError, match=r"evaluate.methods\[1\].*fmnet cannot take _tta"):
        check_methods(["surfmnet_sub", "fmnet_tta"], "evaluate.methods")
