"""Tests of surfmnet.methods.names: the method grammar."""

import pytest

from surfmnet.methods.names import parse_method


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

