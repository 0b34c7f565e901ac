$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  surfmnet workflow configuration (config/config.yaml). This schema owns every key: its type,
  its default (filled in by `validate`) and what it means. Checks that refer to other keys
  (preset names, method names, basis sizes against the stored eigenpairs) are in
  surfmnet/workflow/settings.py and name the key they reject.
type: object
additionalProperties: false
$defs:
  name:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.\\-]*$"
  bounds:
    type: array
    items: {type: integer, minimum: 0}
    minItems: 2
    maxItems: 2
  methods:
    description: method names <base>[_tta][_icp|_zo] (grammar in surfmnet/methods/names.py, checked by surfmnet/workflow/settings.py)
    type: array
    items: {type: string}
  preprocess:
    # per-shape preprocessing, without defaults: the `preprocess` section adds them, while a
    # dataset's `preprocess` overrides only the keys it sets (validate would fill in defaults here)
    type: object
    additionalProperties: false
    properties:
      laplacian:
        enum: [cotan, robust, auto]
        description: >
          cotan (manifold meshes only), robust (intrinsic Delaunay, accepts non-manifold input), or
          auto (cotan where a mesh is manifold, robust where not, with a warning naming the file)
      k_eig:
        type: integer
        minimum: 2
        maximum: 1000
        description: eigenpairs stored per shape; every other basis size must fit in it
      shot:
        type: object
        additionalProperties: false
        properties:
          radius: {type: number, exclusiveMinimum: 0, maximum: 1, description: support radius / sqrt(area)}
          n_bins: {type: integer, minimum: 1, maximum: 64, description: "bins per sector (32 x 11 = 352 dims)"}
      wks:
        type: object
        additionalProperties: false
        properties: {n_energies: {type: integer, minimum: 1}}
      hks:
        type: object
        additionalProperties: false
        properties: {n_times: {type: integer, minimum: 1}}
      geodesics:
        type: object
        additionalProperties: false
        properties:
          method:
            enum: [hybrid, heat, fmm, exact, dijkstra]
            description: >
              distances the tables are scored with: hybrid (exact MMP polyhedral distances within `radius` of
              each source, where they provably are global, and the heat method beyond: the README's protocol),
              heat method or fast marching (potpourri3d), exact MMP everywhere (tvb-gdist; slow), or shortest
              paths along mesh edges
          radius:
            type: number
            exclusiveMinimum: 0
            description: >
              hybrid only - the exact neighbourhood of each source, in units of sqrt(area) (the meshes are
              normalised to unit area)
          subdivisions:
            type: integer
            minimum: 0
            description: >
              rounds of midpoint subdivision the heat / fmm solver (and hybrid's heat part) works on (the surface is unchanged; the
              distances are restricted to the original vertices); each round quarters the edge length and costs
              time. exact and dijkstra take 0 only (see docs/design/geometry_geodesics.md)
  model:
    # fields of the SURFMNet network and loss (surfmnet.methods.surfmnet.SurfmnetConfig), without defaults:
    # the `model` section adds them; a preset, `diffusion.model` and a study variant override any of them
    type: object
    properties:
      n_blocks: {type: integer, minimum: 0, description: residual blocks of the descriptor network}
      branch_width:
        type: integer
        minimum: 0
        description: >
          residual MLP: width inside each block's branch, between its two linear layers (0: the descriptor
          width, the paper's block; smaller: a bottleneck, a cheaper step)
      activation:
        enum: [elu, relu_bn]
        description: elu (the paper's text) or relu_bn (FC-BN-ReLU, the authors' released code)
      k_eig: {type: integer, minimum: 2, description: basis size K of the network's functional maps}
      weights:
        description: w1..w4 of E1 (bijectivity), E2 (orthogonality), E3 (Laplacian), E4 (descriptor products)
        type: array
        items: {type: number, minimum: 0}
        minItems: 4
        maxItems: 4
      enabled:
        description: switches of E1..E4
        type: array
        items: {type: boolean}
        minItems: 4
        maxItems: 4
      e4_fraction: {type: number, exclusiveMinimum: 0, maximum: 1, description: fraction of channels E4 draws per step}
      e4_scale:
        enum: [full, authors]
        description: >
          E4's operators on the sampled vertices: full (sampled mass rescaled by V/n, an estimate of
          the whole-shape operator) or authors (the sampled mass as it is, as the released code: E4 x (n/V)^2)
      e4_normalise: {type: boolean, description: E4 on per-channel unit-norm descriptors (scale-free)}
      e3_evals:
        enum: [raw, normalised]
        description: E3 on the stored eigenvalues (raw, the paper) or on lambda / lambda_K per shape
      zero_init: {type: boolean, description: each residual branch starts at zero (the network starts as the identity)}
      backbone:
        enum: [resmlp, diffusion]
        description: the feature network, the paper's residual MLP or DiffusionNet (Sharp et al. 2022)
      width: {type: integer, minimum: 1, description: "DiffusionNet: width of its blocks"}
      out_dim: {type: integer, minimum: 1, description: "DiffusionNet: width of its output features"}
      diffusion_k: {type: integer, minimum: 2, description: "DiffusionNet: eigenpairs of its learned diffusion"}
      dropout:
        type: number
        minimum: 0
        exclusiveMaximum: 1
        description: >
          DiffusionNet: dropout probability before each linear layer of a block's MLP but the first
          (as the reference MiniMLP; 0 - none)
      fmap_lambda:
        type: number
        minimum: 0
        description: >
          weight of the mask regulariser inside the map solve, relative to ||A_1||_F^2 / K (the
          features' mean squared singular value; 0 - the paper's plain least squares)
      fmap_mask:
        enum: [laplacian, resolvent]
        description: >
          the map solve's mask when fmap_lambda > 0 - laplacian (GeomFmaps, (l1_j - l2_i)^2 on
          lambda / lambda_K per shape) or resolvent (ULRSSM, gamma 0.5; docs/design/diffusionnet.md)
      coupling_weight:
        type: number
        minimum: 0
        description: weight of the spatial-spectral coupling term (soft point maps vs solved maps; 0 - off)
      coupling_tau: {type: number, exclusiveMinimum: 0, description: softmax temperature of the coupling term}
      coupling_samples:
        type: integer
        minimum: 0
        description: vertices per shape the coupling term's soft map uses, drawn each step (0 - every vertex)
  schedule:
    # fields of a training schedule (surfmnet.methods.train_config.TrainConfig), without defaults: a preset
    # adds them
    type: object
    properties:
      batch_size: {type: integer, minimum: 1, description: pairs per step}
      n_steps: {type: integer, minimum: 1}
      lr: {type: number, exclusiveMinimum: 0, description: Adam learning rate}
      n_samples: {type: integer, minimum: 0, description: "vertices sampled per shape per step (0: every vertex)"}
      checkpoint_every: {type: integer, minimum: 1, description: steps between rolling checkpoints}
      precision:
        enum: [auto, float32, bf16]
        description: >-
          bf16 runs the descriptor network under bfloat16 autocast; maps and losses stay float32;
          auto - bf16 where the device computes it natively (CUDA; a CPU with AVX512-BF16 or AMX), else
          float32 (emulated bf16 is many times slower than float32)
      max_seconds:
        type: [number, "null"]
        exclusiveMinimum: 0
        description: wall-clock budget of a training run (null - none)
      grad_norm_every:
        type: integer
        minimum: 0
        description: steps between logged gradient norms of each weighted term (0 - never)
      lr_schedule:
        enum: [constant, cosine]
        description: >-
          learning rate per step - constant, or cosine - a half cosine from lr down to lr * lr_min_fraction at
          n_steps (the schedule follows n_steps also when max_seconds ends the run first); with a schedule
          or a warm-up, logged as the training log's lr column
      warmup_steps:
        type: integer
        minimum: 0
        description: linear warm-up of the learning rate from ~0 to lr over this many steps, before either schedule (0 - none)
      lr_min_fraction:
        type: number
        minimum: 0
        maximum: 1
        description: the cosine schedule's final learning rate as a fraction of lr
      monitor_every:
        type: integer
        minimum: 0
        description: >-
          every this many steps (and at n_steps), the unsupervised loss (no ground truth) on fixed pairs of the
          dataset's validation shapes (split.val, at least two; up to 16 pairs, each with one fixed vertex sample;
          a table's model of a dataset without them watches its training shapes), logged as val_total; the written model is then the one with the lowest val_total, not the last
          (0 - never; the last model)
      patience:
        type: integer
        minimum: 0
        description: >-
          with monitor_every, stop after this many evaluations in a row without a lower val_total (0 - never stop
          early; max_seconds stays the hard cap either way)
      restarts:
        type: integer
        minimum: 1
        description: >-
          candidate seeds (the run's seed, then seed + 1000, seed + 2000, ...) each trained for restart_steps steps;
          the one with the lowest unsupervised loss (no ground truth) on fixed pairs of the training shapes goes on
          to n_steps, the others are dropped (1 - one seed, no screening; costs (restarts - 1) x restart_steps steps)
      restart_steps:
        type: integer
        minimum: 0
        description: >-
          with restarts > 1, the steps each candidate trains before the choice (0 < restart_steps < n_steps)
  overrides:
    # what a preset or a study variant may set: any model or schedule field, nothing else (no defaults here)
    type: object
    allOf: [{$ref: "#/$defs/model"}, {$ref: "#/$defs/schedule"}]
    unevaluatedProperties: false
  variant:
    # a study variant: overrides, and optionally its own seed (the same variant over several seeds)
    type: object
    allOf: [{$ref: "#/$defs/model"}, {$ref: "#/$defs/schedule"}]
    properties:
      seed: {type: integer, minimum: 0, description: "the variant's training seed (default: the first of train.seeds)"}
      train_vertices:
        type: [integer, "null"]
        minimum: 100
        description: "the diffusion study: the variant's diffusion.train_vertices (default: the section's)"
      snapshot_every:
        type: integer
        minimum: 1
        description: "the schedule and diffusion studies: the variant's steps between evaluated snapshots (default: the study's)"
    unevaluatedProperties: false
properties:
  default_datasets:
    description: datasets `snakemake --cores 2` (no target) builds results/<d> for
    type: array
    items: {$ref: "#/$defs/name"}
    default: []
  data_dir:
    description: folder holding <dataset>/{off|shapes}/*.{off,ply,obj} and optional <dataset>/corres/*.vts
    type: string
    default: data
  preprocess:
    # the defaults; the keys and their constraints: $defs/preprocess (shared with datasets.<d>.preprocess)
    $ref: "#/$defs/preprocess"
    default: {}
    properties:
      laplacian: {default: auto}
      k_eig: {default: 150}
      shot:
        default: {}
        properties: {radius: {default: 0.05}, n_bins: {default: 11}}
      wks:
        default: {}
        properties: {n_energies: {default: 100}}
      hks:
        default: {}
        properties: {n_times: {default: 16}}
      geodesics:
        default: {}
        properties: {method: {default: hybrid}, radius: {default: 0.1}, subdivisions: {default: 0}}
  train:
    type: object
    additionalProperties: false
    default: {}
    properties:
      preset: {type: string, default: cpu, description: the schedule (a key of `presets`)}
      seeds:
        type: array
        items: {type: integer, minimum: 0}
        minItems: 1
        uniqueItems: true
        default: [0]
        description: >-
          one model per seed for every method that trains (results/models/<d>/seed<s>/); tables show the
          mean and standard deviation over seeds of each method's mean error; the studies use the first seed
      descriptor:
        enum: [shot, wks, hks, xyz]
        default: shot
        description: "input descriptors of the network (xyz: centred coordinates, randomly rotated in training)"
      device: {enum: [auto, cpu, cuda], default: auto, description: "auto: CUDA when available"}
      fmnet_max_steps:
        type: [integer, "null"]
        minimum: 1
        default: 2000
        description: >
          most steps of the supervised FMNet baseline's training, a cap on its preset's n_steps (its
          steps cost more than SURFMNet's, docs/results.md "Baselines and refinements"; null - the preset's)
  presets:
    description: training schedules by name; each may also override any `model` field
    type: object
    default: {}
    additionalProperties:
      # the keys and their constraints: $defs/schedule and $defs/model; here what is required and the defaults
      $ref: "#/$defs/overrides"
      required: [batch_size, n_steps, lr, n_samples]
      properties:
        checkpoint_every: {default: 100}
        precision: {default: float32}
        max_seconds: {default: null}
        grad_norm_every: {default: 50}
        lr_schedule: {default: constant}
        warmup_steps: {default: 0}
        lr_min_fraction: {default: 0.01}
        monitor_every: {default: 0}
        patience: {default: 0}
        restarts: {default: 1}
        restart_steps: {default: 0}
  model:
    description: the SURFMNet network and loss (the `paper` reading by default)
    $ref: "#/$defs/model"
    unevaluatedProperties: false
    default: {}
    properties:
      n_blocks: {default: 7}
      branch_width: {default: 0}
      activation: {default: elu}
      k_eig: {default: 120}
      weights: {default: [1000.0, 1000.0, 1.0, 100000.0]}
      enabled: {default: [true, true, true, true]}
      e4_fraction: {default: 0.2}
      e4_scale: {default: full}
      e4_normalise: {default: false}
      e3_evals: {default: raw}
      zero_init: {default: false}
      backbone: {default: resmlp}
      width: {default: 128}
      out_dim: {default: 128}
      diffusion_k: {default: 128}
      dropout: {default: 0.0}
      fmap_lambda: {default: 0.0}
      fmap_mask: {default: laplacian}
      coupling_weight: {default: 0.0}
      coupling_tau: {default: 0.07}
      coupling_samples: {default: 0}
  diffusion:
    description: >
      the DiffusionNet methods (diffusion_sub, diffusion_all): SURFMNet's losses on DiffusionNet
      features; `model` overrides the `model` section for them
    type: object
    additionalProperties: false
    default: {}
    properties:
      descriptor:
        enum: [shot, wks, hks, xyz]
        default: wks
        description: "input of the network (xyz: centred coordinates, randomly rotated in training)"
      preset: {type: string, default: diffusion_cpu, description: the schedule (a key of `presets`)}
      train_vertices:
        type: [integer, "null"]
        minimum: 100
        default: 2500
        description: >
          train (and monitor) the DiffusionNet methods on copies of their training shapes decimated to this
          many vertices (remesh style decimated, shapes with fewer kept as they are; a step's cost grows
          linearly with the vertex count); evaluation stays on the shapes as they are. null: train on them too
      model:
        $ref: "#/$defs/model"
        unevaluatedProperties: false
        default: {backbone: diffusion, n_blocks: 4}
  evaluate:
    type: object
    additionalProperties: false
    default: {}
    properties:
      methods:
        $ref: "#/$defs/methods"
        default: [surfmnet_sub, surfmnet_sub_icp, surfmnet_all, surfmnet_all_icp]
      icp_iters: {type: integer, minimum: 0, default: 10, description: iterations of spectral ICP (`_icp`)}
      icp_samples:
        type: [integer, "null"]
        minimum: 1
        default: 1000
        description: >-
          vertices of the target each ICP iteration fits its map on (null - every vertex, pyFM's
          algorithm); the final point map always covers every vertex
      icp_k:
        type: [integer, "null"]
        minimum: 1
        default: 60
        description: >-
          basis size ICP refines in (`_icp`) where it exceeds the map's own K - the map's point map is read as
          a functional map of this size first (null - the map's K); at most the stored eigenpairs
      precision:
        enum: [auto, float32, bf16]
        default: auto
        description: >-
          the feature network at test time - float32, bf16 autocast, or auto (bf16 where the
          device computes it natively, CPUs with AVX512-BF16 or AMX and GPUs, else float32; the maps are
          solved in float64 either way; the diffusion backbone's spectral and sparse products stay
          float32, as in its training)
      nn_precision:
        enum: [float32, float64]
        default: float32
        description: precision of the nearest-neighbour searches of point maps and ICP (float64 - exact)
      point_map:
        description: >-
          how a network's point map is read from its descriptors, per backbone - fmap (nearest neighbours in
          the spectral embedding of the functional map solved from the descriptors, as the paper), features
          (nearest neighbours of the unit-norm descriptors) or induced (the functional map of the features'
          point map in the model's K, read back as fmap; ULRSSM's read-out); refinement (`_icp`, `_zo`) starts
          from the read-out's functional map; the fmap_* methods always read fmap
        type: object
        additionalProperties: false
        default: {}
        properties:
          resmlp: {enum: [fmap, features, induced], default: fmap}
          diffusion: {enum: [fmap, features, induced], default: fmap}
      zoomout:
        type: object
        additionalProperties: false
        default: {}
        properties:
          k_final: {type: integer, minimum: 2, default: 120, description: "ZoomOut's final K (clamped to preprocess.k_eig)"}
          step: {type: integer, minimum: 1, default: 5}
      fmap_basic_iters: {type: integer, minimum: 1, default: 50, description: L-BFGS iterations of fmap_* methods}
      tta:
        description: >-
          test-time adaptation of the `<base>_tta` methods - per test pair, this many Adam steps at this
          learning rate on the pair alone with the model's own unsupervised loss, from the trained
          weights (restored before the next pair; docs/design/methods_tta.md)
        type: object
        additionalProperties: false
        default: {}
        properties:
          steps: {type: integer, minimum: 0, default: 10}
          lr: {type: number, exclusiveMinimum: 0, default: 1.0e-4}
      fmap_k:
        type: [integer, "null"]
        minimum: 2
        default: 120
        description: "basis of Fmap Basic / Fmap Ours Opt (null: the training preset's K)"
      curve_max: {type: number, exclusiveMinimum: 0, default: 0.25, description: largest threshold of the error curves}
  studies:
    type: object
    additionalProperties: false
    default: {}
    properties:
      n_pairs: {type: [integer, "null"], minimum: 1, default: 60, description: "validation pairs per variant (null: all)"}
      preset: {type: [string, "null"], default: study, description: "schedule of every study run (null: the dataset's)"}
      k_values:
        type: array
        items: {type: integer, minimum: 2}
        default: [20, 30, 50, 80, 100, 120, 150]
      correlation:
        type: object
        additionalProperties: false
        default: {}
        properties: {snapshot_every: {type: integer, minimum: 1, default: 25}}
      texture:
        type: object
        additionalProperties: false
        default: {}
        properties:
          n_pairs: {type: integer, minimum: 1, default: 3}
          methods: {$ref: "#/$defs/methods", default: [surfmnet_sub, surfmnet_all]}
      protocols:
        description: >
          results/studies/<d>/protocols.md - these methods under this project's protocol and the
          ULRSSM family's (every ordered test pair incl. self-pairs, Dijkstra geodesics, pooled mean)
        type: object
        additionalProperties: false
        default: {}
        properties:
          methods: {$ref: "#/$defs/methods", default: [diffusion_sub, surfmnet_sub]}
      remeshing:
        description: >
          results/studies/<d>/remeshing.md - <d>'s networks on datasets holding the same test shapes
          meshed otherwise (each with `models_from: <d>`), on the pairs they share with <d>
        type: object
        additionalProperties: false
        default: {}
        properties:
          datasets: {type: array, items: {$ref: "#/$defs/name"}, default: []}
          methods: {$ref: "#/$defs/methods", default: [diffusion_sub, surfmnet_sub]}
      training:
        description: the training study (results/studies/<d>/training.md) - variants under one wall-clock budget
        type: object
        additionalProperties: false
        default: {}
        properties:
          seconds: {type: number, exclusiveMinimum: 0, default: 300, description: wall-clock budget of each variant}
          n_pairs: {type: integer, minimum: 1, default: 15, description: validation pairs each variant is evaluated on}
          snapshots: {type: integer, minimum: 1, default: 4, description: points of each convergence curve}
          variants:
            description: name -> overrides of model and schedule fields (the preset is `studies.training.preset`)
            type: object
            default: {}
            additionalProperties: {$ref: "#/$defs/variant"}
          preset: {type: [string, "null"], default: null, description: "base schedule (null: the dataset's)"}
      schedule:
        description: >-
          the schedule study (results/studies/<d>/schedule.md) - variants of steps, learning-rate schedule,
          samples and early stopping, each run for its own steps and evaluated on every study pair
        type: object
        additionalProperties: false
        default: {}
        properties:
          snapshot_every: {type: integer, minimum: 1, default: 2000, description: steps between evaluated snapshots}
          variants:
            description: name -> overrides of model and schedule fields (the preset is `studies.schedule.preset`)
            type: object
            default: {}
            additionalProperties: {$ref: "#/$defs/variant"}
          preset: {type: [string, "null"], default: null, description: "base schedule (null: the dataset's)"}
      diffusion:
        description: >-
          the diffusion study (results/studies/<d>/diffusion.md) - variants of the DiffusionNet methods'
          fields and schedule (`diffusion.model` over `model`, `diffusion.preset`), each trained for n_steps steps
          with no wall-clock budget and evaluated on every study pair
        type: object
        additionalProperties: false
        default: {}
        properties:
          n_steps: {type: integer, minimum: 1, default: 800, description: steps of every variant}
          snapshot_every: {type: integer, minimum: 1, default: 400, description: steps between evaluated snapshots}
          variants:
            description: name -> overrides of model and schedule fields
            type: object
            default: {}
            additionalProperties: {$ref: "#/$defs/variant"}
  datasets:
    type: object
    default: {}
    propertyNames: {$ref: "#/$defs/name"}
    additionalProperties:
      type: object
      additionalProperties: false
      properties:
        path: {type: string, description: "dataset folder (default: <data_dir>/<name>)"}
        ground_truth: {enum: [vts, identity, none], description: "default: vts where corres/ exists, else none"}
        split:
          type: object
          additionalProperties: false
          description: >-
            [start, stop) index ranges into the shapes sorted by name; ranges must not overlap. The
            studies train on `train` and select on `val` pairs (never test pairs); the final `sub` models
            train on `train` and `val` together
          properties:
            train: {$ref: "#/$defs/bounds"}
            val: {$ref: "#/$defs/bounds"}
            test: {$ref: "#/$defs/bounds"}
        remesh:
          type: object
          additionalProperties: false
          required: [target_vertices]
          properties:
            target_vertices: {type: integer, minimum: 100}
            style:
              enum: [isotropic, adaptive, anisotropic, graded, marching, shuffled, decimated]
              default: isotropic
              description: >
                isotropic (uniform edges), adaptive (MeshLab's curvature-adaptive density),
                anisotropic (triangles elongated 2:1 along the principal axis), graded (one half of
                the surface ~5x denser than the other), marching (marching cubes on the signed
                distance: slivers, vertices off the surface), shuffled (isotropic, vertices in a
                random order) or decimated (quadric edge collapse keeping a subset of the vertices, for
                coarse training copies); surfmnet/geometry/remesh.py
        preset:
          description: training preset for this dataset (overrides train.preset)
          type: string
        diffusion_preset:
          description: the DiffusionNet methods' preset for this dataset (overrides diffusion.preset)
          type: string
        train_from:
          description: cross-dataset setting - train this dataset's networks on another dataset's shapes
          $ref: "#/$defs/name"
        models_from:
          description: >
            evaluate that dataset's trained networks on this one's test shapes (no training here; e.g.
            the same shapes meshed differently)
          $ref: "#/$defs/name"
        preprocess:
          description: overrides of the global `preprocess` section for this dataset (the keys it sets)
          $ref: "#/$defs/preprocess"
        generator:
          type: object
          additionalProperties: false
          properties:
            n_shapes: {type: integer, minimum: 2, default: 12}
            n_vertices: {type: integer, minimum: 200, default: 1000}
            seed: {type: integer, default: 0}
