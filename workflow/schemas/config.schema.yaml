$schema: "https://json-schema.org/draft/2020-12/schema"
description: surfmnet workflow configuration (config/config.yaml)
type: object
additionalProperties: false
required: [default_datasets, data_dir, preprocess, train, presets, model, evaluate, studies, datasets]
$defs:
  name:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.\\-]*$"
  bounds:
    type: array
    items: {type: integer, minimum: 0}
    minItems: 2
    maxItems: 2
properties:
  default_datasets:
    type: array
    items: {$ref: "#/$defs/name"}
  data_dir: {type: string}
  preprocess:
    type: object
    additionalProperties: false
    required: [laplacian, k_eig, shot, wks, hks, geodesics]
    properties:
      laplacian: {enum: [cotan, robust]}
      k_eig: {type: integer, minimum: 2, maximum: 1000}
      shot:
        type: object
        additionalProperties: false
        properties:
          radius: {type: number, exclusiveMinimum: 0, maximum: 1}
          n_bins: {type: integer, minimum: 1, maximum: 64}
      wks:
        type: object
        properties: {n_energies: {type: integer, minimum: 1}}
      hks:
        type: object
        properties: {n_times: {type: integer, minimum: 1}}
      geodesics:
        type: object
        properties: {method: {enum: [heat, fmm, exact]}}
  train:
    type: object
    additionalProperties: false
    required: [preset, seed, descriptor]
    properties:
      preset: {type: string}
      seed: {type: integer}
      descriptor: {enum: [shot, wks, hks]}
      device: {enum: [auto, cpu, cuda]}
  presets:
    type: object
    additionalProperties:
      type: object
      additionalProperties: false
      required: [batch_size, n_steps, lr, n_samples]
      properties:
        batch_size: {type: integer, minimum: 1}
        n_steps: {type: integer, minimum: 1}
        lr: {type: number, exclusiveMinimum: 0}
        n_samples: {type: integer, minimum: 10}
        checkpoint_every: {type: integer, minimum: 1}
        k_eig:
          description: overrides model.k_eig for this schedule
          type: integer
          minimum: 2
        activation:
          description: overrides model.activation for this schedule
          enum: [elu, relu_bn]
  model:
    type: object
    additionalProperties: false
    properties:
      n_blocks: {type: integer, minimum: 0}
      activation: {enum: [elu, relu_bn]}
      k_eig: {type: integer, minimum: 2}
      weights:
        type: array
        items: {type: number, minimum: 0}
        minItems: 4
        maxItems: 4
      enabled:
        type: array
        items: {type: boolean}
        minItems: 4
        maxItems: 4
      e4_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
  evaluate:
    type: object
    additionalProperties: false
    properties:
      methods:
        type: array
        items: {type: string, pattern: "^(surfmnet_(sub|all)|fmap_ours_opt_(sub|all)|fmap_basic|fmnet)(_icp|_zo)?$"}
      icp_iters: {type: integer, minimum: 0}
      zoomout:
        type: object
        additionalProperties: false
        properties:
          k_final: {type: integer, minimum: 2}
          step: {type: integer, minimum: 1}
      fmap_basic_iters: {type: integer, minimum: 1}
      fmap_k: {type: [integer, "null"], minimum: 2}
      curve_max: {type: number, exclusiveMinimum: 0}
  studies:
    type: object
    additionalProperties: false
    properties:
      n_pairs: {type: [integer, "null"], minimum: 1}
      preset: {type: [string, "null"]}
      k_values:
        type: array
        items: {type: integer, minimum: 2}
      correlation:
        type: object
        properties: {snapshot_every: {type: integer, minimum: 1}}
      texture:
        type: object
        properties:
          n_pairs: {type: integer, minimum: 1}
          methods: {type: array, items: {type: string}}
  datasets:
    type: object
    propertyNames: {$ref: "#/$defs/name"}
    additionalProperties:
      type: object
      additionalProperties: false
      properties:
        path: {type: string}
        ground_truth: {enum: [vts, identity, none]}
        split:
          type: object
          additionalProperties: false
          properties:
            train: {$ref: "#/$defs/bounds"}
            test: {$ref: "#/$defs/bounds"}
        remesh:
          type: object
          additionalProperties: false
          required: [target_vertices]
          properties:
            target_vertices: {type: integer, minimum: 100}
        preset:
          description: training preset for this dataset (overrides train.preset)
          type: string
        train_from:
          description: cross-dataset setting - train this dataset's networks on another dataset's shapes
          $ref: "#/$defs/name"
        preprocess:
          description: overrides of the global `preprocess` section for this dataset
          type: object
        generator:
          type: object
          additionalProperties: false
          properties:
            n_shapes: {type: integer, minimum: 2}
            n_vertices: {type: integer, minimum: 200}
            seed: {type: integer}
