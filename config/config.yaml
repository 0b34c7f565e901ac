# surfmnet workflow configuration. Validated against workflow/schemas/config.schema.yaml.
# Every key has a default and a description in the schema; threads and memory are set in the
# rules, and a profile (workflow/profiles/) overrides them.

# `snakemake --cores 2` with no target builds results/<d> for each of these.
default_datasets: [synthetic]

# Where dataset folders live: <data_dir>/<dataset>/{off|shapes}/*.{off,ply,obj} and
# optional <data_dir>/<dataset>/corres/<shape>.vts. A folder here without an entry
# below still works: all shapes are used for training and testing, and evaluation
# runs only where ground truth exists.
data_dir: data

preprocess:
  laplacian: auto           # auto (cotan, or robust where a mesh is non-manifold) | cotan | robust (intrinsic Delaunay)
  k_eig: 150                # eigenpairs stored per shape (the K-sensitivity study goes to 150)
  shot:
    radius: 0.05            # support radius, as a fraction of sqrt(area) (shapes are normalised to unit area)
    n_bins: 11              # 32 sectors x 11 bins = 352 dimensions
  wks: {n_energies: 100}
  hks: {n_times: 16}
  geodesics:
    method: hybrid          # hybrid (exact near each source, heat beyond) | heat | fmm | exact | dijkstra
    radius: 0.1             # hybrid: the exact neighbourhood, in units of sqrt(area)
    subdivisions: 0         # rounds of midpoint subdivision for heat / fmm (distances kept on the original vertices)

train:
  preset: cpu               # a key of `presets` below
  seeds: [0]                # one model per seed for every trained method; tables: mean and std over seeds
  descriptor: shot          # shot | wks | hks: input descriptors of the network
  # the supervised FMNet baseline trains with the dataset's preset, for at most this many steps (about a
  # SURFMNet training's time: its steps cost more; docs/results.md, "Baselines and refinements")
  fmnet_max_steps: 2000

# Training schedules (any `model` field may be overridden per preset). `paper` is the published
# one (meant for a GPU); `cpu` is chosen by the training study (docs/results.md, "Choosing the CPU preset");
# `quick` is for studies and the synthetic main job; `smoke` is for tests.
presets:
  # paper: the published schedule and the paper's reading of the loss (the `model` section: all four
  # terms, raw eigenvalues, E4 on V/n-rescaled operators, ELU, random initialisation)
  paper: {batch_size: 10, n_steps: 10000, lr: 1.0e-3, n_samples: 1500, checkpoint_every: 500}
  # cpu: the training study's best variant (balanced loss, identity start, 3 ReLU + batch-norm blocks,
  # the network under bf16 autocast where the CPU has native bf16, else float32)
  cpu: &cpu {batch_size: 4, n_steps: 8000, lr: 1.0e-3, n_samples: 1000, k_eig: 30, checkpoint_every: 500,
          enabled: [true, true, true, false], e3_evals: normalised, weights: [1.0e+3, 1.0e+3, 1.0e+3, 1.0e+5],
          zero_init: true, activation: relu_bn, n_blocks: 3, precision: auto}
  # cpu_cosine_4000: the cpu preset in half the steps, the learning rate decayed (the schedule study's
  # `cosine_4000` variant, unmonitored); the preset of the faust (7k) and scape_remeshed datasets
  cpu_cosine_4000: {<<: *cpu, n_steps: 4000, lr_schedule: cosine, warmup_steps: 200}
  # cpu_paper: the cpu schedule with the paper's reading of the loss (the `model` section); the base of
  # the training study's variants
  cpu_paper: {batch_size: 4, n_steps: 1000, lr: 1.0e-3, n_samples: 1000, k_eig: 30, checkpoint_every: 100}
  # diffusion_cpu: the DiffusionNet methods' schedule (whole shapes, two pairs per step; step-bound; bf16
  # autocast where the hardware has it; three candidate seeds of 100 steps, the lowest unsupervised loss going on;
  # the model kept at its lowest unsupervised loss on fixed validation pairs, checked every 100 steps;
  # at half the rate, on copies decimated to 2500 vertices (diffusion.train_vertices; R7), for 1800 steps (R9);
  # all chosen by the diffusion study; docs/results.md, "The diffusion study")
  diffusion_cpu: &diffusion_cpu {batch_size: 2, n_steps: 1800, lr: 5.0e-4, n_samples: 0, checkpoint_every: 100,
                                 precision: auto, restarts: 3, restart_steps: 100, monitor_every: 100}
  # diffusion_fast: diffusion_cpu stopped at step 600, a third of its steps: the ten-minute training (R11, R12 in
  # docs/results.md)
  diffusion_fast: {<<: *diffusion_cpu, n_steps: 600}
  # diffusion_long: diffusion_cpu run on to 3600 steps, FAUST_r's DiffusionNet preset (R15 in docs/results.md)
  diffusion_long: {<<: *diffusion_cpu, n_steps: 3600}
  # study: the cpu preset's loss and network on a short schedule, for the ablation / K / correlation studies
  study: {<<: *cpu, n_steps: 1500, checkpoint_every: 250}
  quick: {batch_size: 4, n_steps: 250, lr: 1.0e-3, n_samples: 600, k_eig: 30, checkpoint_every: 50}
  smoke: {batch_size: 2, n_steps: 60, lr: 1.0e-3, n_samples: 500, checkpoint_every: 20}

model:
  n_blocks: 7
  activation: elu           # elu (paper text) | relu_bn (authors' released code)
  k_eig: 120
  weights: [1000.0, 1000.0, 1.0, 100000.0]   # w1..w4 (bijectivity, orthogonality, Laplacian, descriptor products)
  enabled: [true, true, true, true]     # switch E1..E4 on/off
  e4_fraction: 0.2

# The DiffusionNet backbone (Sharp et al. 2022) trained by SURFMNet's losses: methods diffusion_sub,
# diffusion_all (+ _icp, _zo). `model` overrides the `model` section above for them.
diffusion:
  descriptor: wks           # wks | shot | hks | xyz (xyz: randomly rotated in training)
  preset: diffusion_cpu
  train_vertices: 2500      # train on copies decimated to this many vertices (null: on the shapes as they are)
  model: {backbone: diffusion, n_blocks: 4, width: 128, out_dim: 128, diffusion_k: 128, k_eig: 80,
          enabled: [true, true, true, false], e3_evals: normalised, weights: [1.0e+3, 1.0e+3, 1.0e+3, 1.0e+5],
          fmap_lambda: 0.01, fmap_mask: resolvent, coupling_weight: 1000.0, coupling_samples: 1000}

evaluate:
  # opt-in (costly per pair on a CPU; timings in docs/results.md): `_zo` (ZoomOut), the baselines fmap_basic,
  # fmap_ours_opt_sub, fmap_ours_opt_all, fmnet; `_icp`/`_zo` of any base; `_tta` (test-time
  # adaptation, before any refinement: surfmnet_sub_tta_icp) of surfmnet_* and diffusion_*
  methods: [surfmnet_sub, surfmnet_sub_icp, surfmnet_all, surfmnet_all_icp]
  icp_iters: 10
  icp_samples: 1000        # target vertices each ICP iteration fits on (null: all, as pyFM)
  icp_k: 60                # ICP's basis where the map's K is smaller (null: the map's K; docs/results.md, "ICP's basis")
  precision: auto          # the feature network at test time: auto | float32 | bf16 (autocast)
  zoomout: {k_final: 120, step: 5}   # ZoomOut (`<method>_zo`) from the model's K up to k_final
  fmap_basic_iters: 50               # L-BFGS iterations of Fmap Basic / Fmap Ours Opt
  tta: {steps: 10, lr: 1.0e-4}      # test-time adaptation per pair of the `<base>_tta` methods
  # basis size of Fmap Basic / Fmap Ours Opt (null: the training preset's K). They train nothing, so
  # the CPU preset's K = 30 is no saving for them; 120 is the paper's K
  fmap_k: 120
  curve_max: 0.25

# Opt-in studies: snakemake --cores 2 results/studies/<dataset>/{ablation.md,k_sensitivity.png,correlation.png,texture}
studies:
  n_pairs: 60               # validation pairs each study variant is evaluated on (null: all)
  # Schedule of every ablation / K / correlation run (null: the dataset's preset). `study` keeps the
  # 16 runs of the ablation and K studies short on a CPU; the studies compare variants under one
  # short schedule, so their absolute errors are above the main table's (use `paper` on a GPU).
  preset: study
  k_values: [20, 30, 50, 80, 100, 120, 150]
  correlation: {snapshot_every: 25}
  texture: {n_pairs: 3, methods: [surfmnet_sub, surfmnet_all, surfmnet_all_zo, fmap_basic]}
  # results/studies/<d>/protocols.md: this project's protocol and the ULRSSM family's
  protocols: {methods: [diffusion_sub, surfmnet_sub]}
  # results/studies/<d>/remeshing.md: <d>'s networks on the same test shapes meshed otherwise
  remeshing:
    datasets: [faust_iso12k, faust_graded, faust_anisotropic, faust_marching, faust_shuffled]
    methods: [diffusion_sub, surfmnet_sub]
  # results/studies/<d>/training.md: variants of the loss conventions, initialisation and schedule,
  # each trained for `seconds` of wall-clock time from `preset` (null: the dataset's) and evaluated
  # on the first `n_pairs` validation pairs; each entry overrides model / preset fields
  training:
    seconds: 300
    n_pairs: 15
    snapshots: 4
    preset: cpu_paper
    variants:
      paper_reading: {}                                    # all four terms, raw eigenvalues, V/n-rescaled E4
      e4_off: {enabled: [true, true, true, false]}         # the released code's loss
      balanced: &balanced                                  # E4 off, E3 on lambda/lambda_K, identity start
        {enabled: [true, true, true, false], e3_evals: normalised, weights: [1.0e+3, 1.0e+3, 1.0e+3, 1.0e+5],
         zero_init: true}
      balanced_e4_authors: {<<: *balanced, enabled: [true, true, true, true], e4_scale: authors}
      balanced_relu_bn: &relu_bn {<<: *balanced, activation: relu_bn}
      balanced_all_vertices: {<<: *balanced, n_samples: 0, batch_size: 1}
      balanced_bf16: {<<: *balanced, precision: bf16}
      relu_bn_lr3x: {<<: *relu_bn, lr: 3.0e-3}        # balanced_relu_bn (the former cpu preset) at 3x the learning rate
      relu_bn_3_blocks: {<<: *relu_bn, n_blocks: 3}   # 3 residual blocks, not 7
      relu_bn_1_block: {<<: *relu_bn, n_blocks: 1}
      relu_bn_500_samples: {<<: *relu_bn, n_samples: 500}
      relu_bn_bf16: {<<: *relu_bn, precision: bf16}
      relu_bn_3_blocks_bf16: {<<: *relu_bn, n_blocks: 3, precision: bf16}
      relu_bn_1_block_bf16: {<<: *relu_bn, n_blocks: 1, precision: bf16}
  # results/studies/<d>/schedule.md: the dataset's preset (null) against a schedule of half the steps with a
  # decaying learning rate and against bottleneck blocks (a cheaper step), each over three seeds, the model
  # kept at the lowest unsupervised validation loss (monitor_every); each variant runs its own steps, with a snapshot evaluated every `snapshot_every` steps
  # (the shorter and fewer-sample variants measured earlier: docs/results.md, "The schedule study")
  schedule:
    preset: null
    snapshot_every: 2000
    variants:
      as_preset: &as_preset {monitor_every: 250}           # as is; logs the validation loss (never stops early)
      cosine_4000: &cosine_4000 {n_steps: 4000, lr_schedule: cosine, warmup_steps: 200, monitor_every: 250}
      as_preset_seed1: {<<: *as_preset, seed: 1}           # the candidates, over two more seeds each
      as_preset_seed2: {<<: *as_preset, seed: 2}
      cosine_4000_seed1: {<<: *cosine_4000, seed: 1}
      cosine_4000_seed2: {<<: *cosine_4000, seed: 2}
      bottleneck_176: &bottleneck_176 {<<: *as_preset, branch_width: 176}   # a cheaper step: each block's branch at half width
      bottleneck_176_seed1: {<<: *bottleneck_176, seed: 1}
      bottleneck_176_seed2: {<<: *bottleneck_176, seed: 2}
      batch_2: &batch_2 {<<: *as_preset, batch_size: 2}   # half the pairs per step: half the FLOPs of a step
      batch_2_seed1: {<<: *batch_2, seed: 1}
      batch_2_seed2: {<<: *batch_2, seed: 2}
      batch_1: &batch_1 {<<: *as_preset, batch_size: 1}   # a quarter of the FLOPs: the fixed-budget trade-off
      batch_1_seed1: {<<: *batch_1, seed: 1}
      batch_1_seed2: {<<: *batch_1, seed: 2}
      batch_1_2000: &batch_1_2000 {<<: *batch_1, n_samples: 2000}   # half the FLOPs: batch_2's, in vertices not pairs
      batch_1_2000_seed1: {<<: *batch_1_2000, seed: 1}
      batch_1_2000_seed2: {<<: *batch_1_2000, seed: 2}
  # results/studies/<d>/diffusion.md: DiffusionNet variants (over `diffusion.model` and `diffusion.preset`),
  # each trained for n_steps steps (unless it sets its own), no wall-clock budget, and evaluated on every study pair
  diffusion:
    n_steps: 800
    snapshot_every: 400
    variants:
      # the arms up to `resolvent` ran with the defaults of their day, pinned here so that they reproduce: the
      # coupling term on 2500 samples, the Laplacian mask, one seed (no restarts), the rate 1e-3, the 5k shapes
      as_default: &diffusion_then {coupling_samples: 2500, fmap_mask: laplacian, restarts: 1, lr: 1.0e-3,
                                   train_vertices: null}   # of 2026-12-18
      cosine: {<<: *diffusion_then, lr_schedule: cosine, warmup_steps: 50}   # the rate decayed to 1% by the end
      dropout: {<<: *diffusion_then, dropout: 0.5}                 # the reference DiffusionNet's p
      float32: &diffusion_float32 {<<: *diffusion_then, precision: float32}   # float32 (before `auto`) against
      float32_seed1: {<<: *diffusion_float32, seed: 1}   # bf16 autocast, over three seeds
      float32_seed2: {<<: *diffusion_float32, seed: 2}
      bf16: &diffusion_bf16 {<<: *diffusion_then, precision: bf16}
      bf16_seed1: {<<: *diffusion_bf16, seed: 1}
      bf16_seed2: {<<: *diffusion_bf16, seed: 2}
      batch_2_400: &diffusion_batch_2 {<<: *diffusion_bf16, batch_size: 2, n_steps: 400}   # two pairs per step in
      batch_2_400_seed1: {<<: *diffusion_batch_2, seed: 1}                                # half the steps: bf16's
      batch_2_400_seed2: {<<: *diffusion_batch_2, seed: 2}                                # network FLOPs
      resolvent: &diffusion_resolvent {<<: *diffusion_batch_2, fmap_mask: resolvent}   # ULRSSM's mask in the
      resolvent_seed1: {<<: *diffusion_resolvent, seed: 1}                                # solve, against
      resolvent_seed2: {<<: *diffusion_resolvent, seed: 2}                                # batch_2_400's Laplacian one
      coupling_1000: &diffusion_coupling {<<: *diffusion_batch_2, coupling_samples: 1000}   # the coupling term on
      coupling_1000_seed1: {<<: *diffusion_coupling, seed: 1}                                # 1000 samples, not
      coupling_1000_seed2: {<<: *diffusion_coupling, seed: 2}                                # 2500
      restarts: &diffusion_restarts {<<: *diffusion_coupling, restarts: 3, restart_steps: 100}   # 3 seeds x 100
      restarts_seed1: {<<: *diffusion_restarts, seed: 1}                                        # steps, the lowest
      restarts_seed2: {<<: *diffusion_restarts, seed: 2}                                        # loss goes on
      resolvent_restarts: &diffusion_resolvent_restarts {<<: *diffusion_restarts, fmap_mask: resolvent}
      resolvent_restarts_seed1: {<<: *diffusion_resolvent_restarts, seed: 1}
      resolvent_restarts_seed2: {<<: *diffusion_resolvent_restarts, seed: 2}
      # the preset's own length (900 steps), with the validation loss watched every 100 steps (the model kept at its
      # lowest; snapshots at 300, 600 and 900 hold the last weights), against the Laplacian mask without restarts;
      # the rate and vertices of their day pinned (1e-3, the shapes as they are)
      preset_900: &diffusion_preset_900 {fmap_mask: resolvent, coupling_samples: 1000, restarts: 3, restart_steps: 100,
                                         batch_size: 2, n_steps: 900, monitor_every: 100, snapshot_every: 300,
                                         lr: 1.0e-3, train_vertices: null}
      preset_900_seed1: {<<: *diffusion_preset_900, seed: 1}
      preset_900_seed2: {<<: *diffusion_preset_900, seed: 2}
      laplacian_900: &diffusion_laplacian_900 {<<: *diffusion_preset_900, fmap_mask: laplacian, restarts: 1, restart_steps: 0}
      laplacian_900_seed1: {<<: *diffusion_laplacian_900, seed: 1}
      laplacian_900_seed2: {<<: *diffusion_laplacian_900, seed: 2}
      # the preset at 900 steps with the rate decayed (half cosine, 1e-3 to 1e-5 at step 900, no warm-up, so the
      # 100-step screening runs at 97-100% of the constant rate), against preset_900's constant rate
      cosine_900: &diffusion_cosine_900 {<<: *diffusion_preset_900, lr_schedule: cosine}
      cosine_900_seed1: {<<: *diffusion_cosine_900, seed: 1}
      cosine_900_seed2: {<<: *diffusion_cosine_900, seed: 2}
      # twice the preset's steps; on dataset faust_remeshed_coarse (trained on FAUST_r decimated to 2500 vertices,
      # scored on the 5k validation pairs) about the time of preset_900 on the 5k shapes
      preset_1800: &diffusion_preset_1800 {<<: *diffusion_preset_900, n_steps: 1800, snapshot_every: 600}
      preset_1800_seed1: {<<: *diffusion_preset_1800, seed: 1}
      preset_1800_seed2: {<<: *diffusion_preset_1800, seed: 2}
      # preset_900 at half the learning rate: on the coarse copies two of three seeds jumped at 1e-3
      half_lr_900: &diffusion_half_lr_900 {<<: *diffusion_preset_900, lr: 5.0e-4}
      half_lr_900_seed1: {<<: *diffusion_half_lr_900, seed: 1}
      half_lr_900_seed2: {<<: *diffusion_half_lr_900, seed: 2}
      # half_lr_900 at twice the steps (on faust_remeshed_coarse: about one 5k preset_900's time)
      half_lr_1800: &diffusion_half_lr_1800 {<<: *diffusion_half_lr_900, n_steps: 1800, snapshot_every: 600}
      half_lr_1800_seed1: {<<: *diffusion_half_lr_1800, seed: 1}
      half_lr_1800_seed2: {<<: *diffusion_half_lr_1800, seed: 2}
      # half_lr_1800 with the reference's dropout (p = 0.5 in each block's MLP), float32 as half_lr_1800 ran (R13)
      dropout_1800: &diffusion_dropout_1800 {<<: *diffusion_half_lr_1800, dropout: 0.5, precision: float32}
      dropout_1800_seed1: {<<: *diffusion_dropout_1800, seed: 1}
      dropout_1800_seed2: {<<: *diffusion_dropout_1800, seed: 2}
      # half_lr_1800 in bf16 (what `precision: auto` trains on a CPU with native bf16; half_lr_1800 ran float32) and
      # run on to 3600 steps; a snapshot every 300 steps, so that the 1800-step model is among them (R14, R15)
      bf16_3600: &diffusion_bf16_3600 {<<: *diffusion_half_lr_1800, n_steps: 3600, snapshot_every: 300, precision: bf16}
      bf16_3600_seed1: {<<: *diffusion_bf16_3600, seed: 1}
      bf16_3600_seed2: {<<: *diffusion_bf16_3600, seed: 2}
      # the default (1800 steps) run on to 3600, its fields of 2026-12-24 pinned; a snapshot every 300 steps, so that
      # the default's own model (its lowest monitored loss up to step 1800) is among them (SCAPE_r: R10)
      steps_3600: &diffusion_steps_3600 {fmap_mask: resolvent, coupling_samples: 1000, restarts: 3, restart_steps: 100,
                                         batch_size: 2, n_steps: 3600, monitor_every: 100, snapshot_every: 300,
                                         lr: 5.0e-4, train_vertices: 2500}
      steps_3600_seed1: {<<: *diffusion_steps_3600, seed: 1}
      steps_3600_seed2: {<<: *diffusion_steps_3600, seed: 2}

datasets:
  synthetic:
    generator: {n_shapes: 12, n_vertices: 1000, seed: 0}
    # a wider SHOT radius for the coarse synthetic shapes, so it holds about as many vertices as the
    # default does on the 5k-vertex benchmarks (config/README.md, "The synthetic dataset's SHOT radius")
    preprocess: {shot: {radius: 0.12}}
    preset: quick             # the default main job: a few minutes on a laptop
    ground_truth: vts
    split: {train: [0, 6], val: [6, 8], test: [8, 12]}
  # the published splits (train 0-79, test 80-99) with the last 10 training shapes held out for
  # validation: the studies select on their pairs; the final `sub` models train on train + val
  faust:
    ground_truth: identity
    preset: cpu_cosine_4000
    split: {train: [0, 70], val: [70, 80], test: [80, 100]}
  faust_remeshed:
    ground_truth: vts
    diffusion_preset: diffusion_long
    split: {train: [0, 70], val: [70, 80], test: [80, 100]}
  # FAUST_r's shapes decimated to 2500 of their vertices, and FAUST_r with its networks trained on those: the
  # diffusion study's coarse arms (results/studies/faust_remeshed_coarse/diffusion/<arm>)
  faust_remeshed_2k5:
    path: data/faust_remeshed
    ground_truth: none
    remesh: {target_vertices: 2500, style: decimated}
    split: {train: [0, 70], val: [70, 80], test: [80, 100]}
  faust_remeshed_coarse:
    path: data/faust_remeshed
    ground_truth: vts
    train_from: faust_remeshed_2k5
    split: {train: [0, 70], val: [70, 80], test: [80, 100]}
  faust_5k:                 # FAUST remeshed here, independently per shape, carrying ground truth
    path: data/faust
    ground_truth: identity
    remesh: {target_vertices: 5000}
    split: {train: [0, 70], val: [70, 80], test: [80, 100]}
  scape_remeshed:                # mesh000-mesh050 train (the last 10 held out for validation), mesh052-mesh071 test
    ground_truth: vts
    preset: cpu_cosine_4000
    split: {train: [0, 41], val: [41, 51], test: [51, 71]}
  # FAUST test shapes meshed five other ways (ground truth carried), matched by the networks trained on
  # faust_remeshed: results/studies/faust_remeshed/remeshing.md
  faust_iso12k: &faust_meshed_otherwise
    path: data/faust
    ground_truth: identity
    models_from: faust_remeshed
    remesh: {target_vertices: 12000}
    preprocess: {geodesics: {radius: 0.05}}
    split: {test: [80, 86]}
  faust_graded:
    <<: *faust_meshed_otherwise
    remesh: {target_vertices: 10000, style: graded}
  faust_anisotropic:
    <<: *faust_meshed_otherwise
    remesh: {target_vertices: 10000, style: anisotropic}
  faust_marching:
    <<: *faust_meshed_otherwise
    remesh: {target_vertices: 14000, style: marching}
  faust_shuffled:
    <<: *faust_meshed_otherwise
    remesh: {target_vertices: 5000, style: shuffled}
  # cross-dataset settings (F_r -> S_r, S_r -> F_r): the networks of one dataset (its `sub` and `all`
  # models, every seed) evaluated on the other's test pairs; nothing is trained for these two
  scape_from_faust:
    path: data/scape_remeshed
    models_from: faust_remeshed
    ground_truth: vts
    split: {test: [51, 71]}
  faust_from_scape:
    path: data/faust_remeshed
    models_from: scape_remeshed
    ground_truth: vts
    split: {test: [80, 100]}
