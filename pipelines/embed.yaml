pipeline: embed
description: >
  Mark one mesh with a keyed watermark: prepare, choose the carrier domain (domain auto: the
  sphere -- spherical map, sampling, Butterfly lifting wavelets, 3 levels -- for one closed
  genus-0 part, else the spectral domain for any topology), spread-spectrum embedding along the
  normals, back onto the input's own vertices; writes the marked mesh and its record. What
  `meshmark embed` runs.
secrets: [key]
params:
  input: synthetic
  output: "{name}-marked.ply"
  record: "{name}.mmrec"
  key: ""
  message: ""
  image: ""
  bits: ""
  target_rms: 0.0003
  ecc: auto
  recompute_normals: false
  domain: auto
  parameterizer: cmcf
  wavelet: butterfly-lifting
  levels: 3
  layer_bits: 32  # the short layer: a keyed 32-bit ID decoded where the payload is not (0: none)
nodes:
  source:
    stage: io.read
    params: {paths: ["${input}"]}
  prepare:
    stage: mesh.prepare
    inputs: {mesh: source}
    params: {domain: "${domain}"}
  stretch:  # scrypt in a background thread while the carrier domain is built
    stage: watermark.stretch-key
    inputs: {prepared: prepare}
    params: {key: "${key}"}
  analyze:
    stage: domain.carrier
    impl: "${domain}"
    inputs: {prepared: prepare}
    params: {parameterizer: "${parameterizer}", wavelet: "${wavelet}", levels: "${levels}"}
  payload:
    stage: watermark.payload
    params: {message: "${message}", image: "${image}", bits: "${bits}"}
  embed:
    stage: watermark.embed
    impl: spread
    inputs: {coefficients: analyze, prepared: prepare, payload: payload, stretch: stretch}
    params: {key: "${key}", target_rms: "${target_rms}", ecc: "${ecc}", layer_bits: "${layer_bits}"}
  record:  # the marked mesh and its record, written as a pair: both files or neither
    stage: watermark.write-record
    inputs: {marked: embed}
    params: {path: "${record}", mesh_path: "${output}", key: "${key}", recompute_normals: "${recompute_normals}"}
