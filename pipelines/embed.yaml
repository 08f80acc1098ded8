pipeline: embed
description: >
  Mark one mesh with a keyed watermark: prepare, map to the sphere, sample, Butterfly lifting
  wavelets (3 levels), spread-spectrum embedding along the normals, back onto the input's own
  vertices; writes the marked mesh and its record. What `meshmark embed` runs.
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
  parameterizer: cmcf
  wavelet: butterfly-lifting
  levels: 3
nodes:
  source:
    stage: io.read
    params: {paths: ["${input}"]}
  prepare:
    stage: mesh.prepare
    inputs: {mesh: source}
  sphere:
    stage: parameterize.sphere
    impl: "${parameterizer}"
    inputs: {mesh: prepare.mesh}
  sample:
    stage: sample.sphere
    inputs: {sphere: sphere}
  analyze:
    stage: wavelet.analyze
    impl: "${wavelet}"
    inputs: {sampling: sample}
    params: {levels: "${levels}"}
  payload:
    stage: watermark.payload
    params: {message: "${message}", image: "${image}", bits: "${bits}"}
  embed:
    stage: watermark.embed
    impl: spread
    inputs: {coefficients: analyze, prepared: prepare, payload: payload}
    params: {key: "${key}", target_rms: "${target_rms}", ecc: "${ecc}"}
  record:
    stage: watermark.write-record
    inputs: {marked: embed}
    params: {path: "${record}", key: "${key}"}
  write:
    stage: io.write
    inputs: {mesh: record.mesh}
    params: {path: "${output}"}
