pipeline: paper
description: >
  The paper's experiment (section 4) on each model: compress (edge collapse + MLFF network,
  ONNX), map to the sphere, sample, Butterfly lifting wavelets (3 levels), embed a logo (the
  built-in one sized to the model's capacity, or --set image=FILE), the paper's eight attacks,
  plus a round trip through meshmark's own compressor (lossy-mlff), register (ICP), extract, BER and distortion; and the same in the normal (uncompressed) domain,
  the paper's reference method [13], so the report puts Tables 4.2 and 4.3 side by side.
secrets: [key]
params:
  title: "meshmark: the paper's experiment"
  models: [synthetic]
  key: meshmark-demo-key
  image: ""
  target_rms: 0.0003
  ecc: none
  face_ratio: 0.3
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
  compress:
    stage: compress.mlff
    inputs: {mesh: source}
    params: {face_ratio: "${face_ratio}"}
  compression:
    stage: metric.compression
    inputs: {original: source, compressed: compress}

  # ---- compressed domain ----
  prepare_c:
    stage: mesh.prepare
    inputs: {mesh: compress}
    tag: domain=compressed
  sphere_c:
    stage: parameterize.sphere
    impl: "${parameterizer}"
    inputs: {mesh: prepare_c.mesh}
  sample_c:
    stage: sample.sphere
    inputs: {sphere: sphere_c}
  wavelet_c:
    stage: wavelet.analyze
    impl: "${wavelet}"
    inputs: {sampling: sample_c}
    params: {levels: 3}
  embed_c:
    stage: watermark.embed
    impl: spread
    inputs: {coefficients: wavelet_c, prepared: prepare_c, payload: payload}
    params: {key: "${key}", target_rms: "${target_rms}", ecc: "${ecc}"}
  attack_c:
    stage: attack.paper
    inputs: {mesh: embed_c.mesh}
    sweep: {name: "${attacks}"}
    tag: "attack={name}"
  recompress_c:
    stage: compress.mlff
    inputs: {mesh: embed_c.mesh}
    params: {face_ratio: 1.0}
    tag: attack=lossy-mlff
  align_c:
    stage: register.align
    inputs: {suspect: [embed_c.mesh, attack_c, recompress_c], reference: prepare_c.mesh}
  extract_c:
    stage: watermark.extract
    inputs: {suspect: align_c, record: embed_c.record, expected: embed_c}
    params: {key: "${key}"}
  ber_c:
    stage: watermark.row
    inputs: {extraction: extract_c}
    params: {domain: compressed}
  distortion_c:
    stage: metric.distortion
    inputs: {marked: embed_c.mesh, reference: compress}
  picture_c:
    stage: report.displacement
    inputs: {marked: embed_c.mesh, reference: compress}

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
    inputs: {row: [compression, ber_c, distortion_c, picture_c, ber_n, distortion_n, picture_n]}
    params: {title: "${title}"}
