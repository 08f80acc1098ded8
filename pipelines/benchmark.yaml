pipeline: benchmark
description: >
  The 3D watermarking robustness benchmark of Wang, Lavoué, Denis and Baskurt (SMI 2010), as its
  authors implemented the attacks: element re-ordering, uniform noise, Laplacian smoothing,
  coordinate quantization, similarity transforms, simplification, subdivision, cropping (and Draco,
  the codec users would pick). A 256-bit payload with error correction; BER, detection and
  registration per attack and strength, for any list of models (--set models=[a.obj, b.ply]).
  Past the 2010 strengths (issue 14): noise 1 %, smoothing x100, quantization to 6 bits, cropping 70 %,
  Taubin smoothing and isotropic remeshing at 1x and 2x the mean edge length; the MSDM2 surrogate beside
  Hausdorff and MRMS. The heavy re-extractions (marching cubes, simulated scan) are in benchmark-frontier.
secrets: [key]
params:
  title: "meshmark: robustness benchmark (Wang et al., SMI 2010)"
  models: [synthetic]
  key: meshmark-benchmark-key
  bits: "0110100001100101011011000110110001101111001000000111011101101111011100100110110001100100001000010110100001100101011011000110110001101111001000000111011101101111011100100110110001100100001000010110100001100101011011000110110001101111001000000111011101101111"
  target_rms: 0.0003
  ecc: auto
  parameterizer: cmcf
  wavelet: butterfly-lifting
  noise: [0.0005, 0.001, 0.003, 0.005, 0.01]
  smoothing: [5, 10, 30, 50, 100]
  quantization: [6, 7, 8, 9, 10, 11]
  simplification: [0.9, 0.7, 0.5, 0.3, 0.1]
  cropping: [0.1, 0.3, 0.5, 0.7]
  taubin: [10, 50]
  remeshing: [1.0, 2.0]
nodes:
  source:
    stage: io.read
    params: {paths: "${models}"}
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
  wavelets:
    stage: wavelet.analyze
    impl: "${wavelet}"
    inputs: {sampling: sample}
  payload:
    stage: watermark.payload
    params: {bits: "${bits}"}
  embed:
    stage: watermark.embed
    impl: spread
    inputs: {coefficients: wavelets, prepared: prepare, payload: payload}
    params: {key: "${key}", target_rms: "${target_rms}", ecc: "${ecc}"}
  # ---- attacks ----
  reorder:
    stage: attack.reorder
    inputs: {mesh: embed.mesh}
    tag: attack=reorder
  noise:
    stage: attack.noise
    inputs: {mesh: embed.mesh}
    sweep: {intensity: "${noise}"}
    tag: attack=noise
  smooth:
    stage: attack.smooth
    inputs: {mesh: embed.mesh}
    sweep: {iterations: "${smoothing}"}
    tag: attack=smooth
  quantize:
    stage: attack.quantize
    inputs: {mesh: embed.mesh}
    sweep: {bits: "${quantization}"}
    tag: attack=quantize
  similarity:
    stage: attack.similarity
    inputs: {mesh: embed.mesh}
    sweep: {seed: [1, 2, 3]}
    tag: attack=similarity
  translate:
    stage: attack.translate
    inputs: {mesh: embed.mesh}
    params: {offset: [20.0, -5.0, -13.0]}
    tag: attack=translate
  rotate:
    stage: attack.rotate
    inputs: {mesh: embed.mesh}
    params: {angles: [30.0, 0.0, 60.0]}
    tag: attack=rotate
  scale:
    stage: attack.scale
    inputs: {mesh: embed.mesh}
    params: {factors: [0.6, 2.0, 3.0]}
    tag: attack=scale
  simplify:
    stage: attack.simplify
    inputs: {mesh: embed.mesh}
    sweep: {ratio: "${simplification}"}
    tag: attack=simplify
  subdivide:
    stage: attack.subdivide
    inputs: {mesh: embed.mesh}
    sweep: {scheme: [loop, midpoint, sqrt3]}
    tag: attack=subdivide
  crop:
    stage: attack.crop
    inputs: {mesh: embed.mesh}
    sweep: {fraction: "${cropping}"}
    tag: attack=crop
  draco:
    stage: attack.draco
    inputs: {mesh: embed.mesh}
    sweep: {bits: [11, 14]}
    tag: attack=draco
  taubin:
    stage: attack.taubin
    inputs: {mesh: embed.mesh}
    sweep: {iterations: "${taubin}"}
    tag: attack=taubin
  remesh:
    stage: attack.remesh
    inputs: {mesh: embed.mesh}
    sweep: {relative: "${remeshing}"}
    tag: attack=remesh
  # ---- verification ----
  align:
    stage: register.align
    inputs:
      suspect: [embed.mesh, reorder, noise, smooth, quantize, similarity, translate, rotate, scale, simplify, subdivide, crop, draco, taubin, remesh]
      reference: prepare.mesh
  extract:
    stage: watermark.extract
    inputs: {suspect: align, record: embed.record, expected: embed}
    params: {key: "${key}"}
  ber:
    stage: watermark.row
    inputs: {extraction: extract}
  distortion:
    stage: metric.distortion
    inputs: {marked: embed.mesh, reference: source}
  perceptual:
    stage: metric.perceptual
    impl: msdm2
    inputs: {marked: embed.mesh, reference: source}
  report:
    stage: report.tables
    inputs: {row: [ber, distortion, perceptual]}
    params: {title: "${title}"}
