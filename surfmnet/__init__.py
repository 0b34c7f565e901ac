"""surfmnet: unsupervised deep functional maps for dense 3D shape correspondence (SURFMNet,
Roufosse, Sharma, Ovsjanikov, ICCV 2019), layer by layer:

geometry/ -> cache -> fmap/ (layer, penalties, convert, refine) -> networks/ -> methods/
(surfmnet, training, fmnet, fmap_basic) -> evaluation/ -> workflow/ (the Snakemake glue).
"""

__version__ = "0.1.0"
