"""Correspondence methods: SURFMNet (model, training), the FMNet and Fmap Basic baselines, and the
method names of the workflow.
"""
