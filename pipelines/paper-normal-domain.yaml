pipeline: paper-normal-domain
description: >
  The paper's reference method [13] (its Table 4.3): the same watermarking as pipelines/paper.yaml
  but in the normal domain, on the uncompressed model.
secrets: [key]
params:
  title: "meshmark: normal-domain watermarking (the paper's reference [13])"
  models: [synthetic]
  key: meshmark-demo-key
  image: ""
  target_rms: 0.0003
  ecc: none
  parameterizer: cmcf
  wavelet: butterfly-lifting
  attacks: [translate-1, translate-2, rotate-y30, rotate-x30-z60, scale-0.6-2-3, scale-3-0.5-0.2, subdivide-1to4, lossy-compression]
nodes:
  source:
    stage: io.read
    params: {paths: "${models}"}
  payload:
    stage: watermark.payload
    params: {image: "${image}"}

  # ---- normal domain ----
  prepare_n:
    stage: mesh.prepare
    inputs: {mesh: source}
    tag: domain=normal
  sphere_n:
    stage: parameterize.sphere
    impl: "${parameterizer}"
    inputs: {mesh: prepare_n.mesh}
  sample_n:
    stage: sample.sphere
    inputs: {sphere: sphere_n}
  wavelet_n:
    stage: wavelet.analyze
    impl: "${wavelet}"
    inputs: {sampling: sample_n}
    params: {levels: 3}
  embed_n:
    stage: watermark.embed
    impl: spread
    inputs: {coefficients: wavelet_n, prepared: prepare_n, payload: payload}
    params: {key: "${key}", target_rms: "${target_rms}", ecc: "${ecc}"}
  attack_n:
    stage: attack.paper
    inputs: {mesh: embed_n.mesh}
    sweep: {name: "${attacks}"}
    tag: "attack={name}"
  recompress_n:
    stage: compress.mlff
    inputs: {mesh: embed_n.mesh}
    params: {face_ratio: 1.0}
    tag: attack=lossy-mlff
  align_n:
    stage: register.align
    inputs: {suspect: [embed_n.mesh, attack_n, recompress_n], reference: prepare_n.mesh}
  extract_n:
    stage: watermark.extract
    inputs: {suspect: align_n, record: embed_n.record, expected: embed_n}
    params: {key: "${key}"}
  ber_n:
    stage: watermark.row
    inputs: {extraction: extract_n}
    params: {domain: normal}
  distortion_n:
    stage: metric.distortion
    inputs: {marked: embed_n.mesh, reference: source}
  picture_n:
    stage: report.displacement
    inputs: {marked: embed_n.mesh, reference: source}
  report:
    stage: report.tables
    inputs: {row: [ber_n, distortion_n, picture_n]}
    params: {title: "${title}"}
