"""Workflow glue (torch-free where Snakemake parses it): datasets, config checks, per-shape stages,
code versions, rule logging.
"""
