"""Correspondence methods: SURFMNet (model, training), the FMNet and Fmap Basic baselines, the
method names of the workflow, and the `_tta` methods' test-time adaptation.
"""
