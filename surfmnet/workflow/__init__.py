"""Workflow glue (torch-free where Snakemake parses it): datasets, config checks, per-shape stages,
the synthetic dataset, code versions, rule logging.
"""
