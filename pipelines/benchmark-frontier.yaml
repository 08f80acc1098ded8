pipeline: benchmark-frontier
description: >
  The robustness frontier of issue 14: the attacks attackers actually use, at the strengths where marks
  are lost. Noise 1 % (of the mean distance to the centroid), Laplacian (lambda 0.1) and Taubin smoothing
  x50, quantization to 7 bits, simplification to 10 %, cropping away 50 % and 70 %, isotropic remeshing at
  1x and 2x the mean edge length, marching-cubes re-extraction from the winding-number grid at 256 and
  128 cells (FuncEvade), a simulated scan (50k samples, depth noise 0.1 % of the diagonal, reconstruction),
  and remeshing + similarity + noise 0.2 % combined. A 256-bit payload at the default budget; BER,
  detection and registration per attack, the MSDM2 surrogate beside Hausdorff and MRMS. Heavy: the
  256-cell re-extraction alone takes tens of seconds per model.
secrets: [key]
params:
  title: "meshmark: robustness frontier (issue 14)"
  models: [synthetic]
  key: meshmark-benchmark-key
  bits: "0110100001100101011011000110110001101111001000000111011101101111011100100110110001100100001000010110100001100101011011000110110001101111001000000111011101101111011100100110110001100100001000010110100001100101011011000110110001101111001000000111011101101111"
  target_rms: 0.0003
  ecc: auto
  parameterizer: cmcf
  wavelet: butterfly-lifting
  marching_cubes: [256, 128]
  scan_reconstruction: winding-number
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
  noise:
    stage: attack.noise
    inputs: {mesh: embed.mesh}
    params: {intensity: 0.01}
    tag: attack=noise
  smooth:
    stage: attack.smooth
    inputs: {mesh: embed.mesh}
    params: {iterations: 50}
    tag: attack=smooth
  taubin:
    stage: attack.taubin
    inputs: {mesh: embed.mesh}
    params: {iterations: 50}
    tag: attack=taubin
  quantize:
    stage: attack.quantize
    inputs: {mesh: embed.mesh}
    params: {bits: 7}
    tag: attack=quantize
  simplify:
    stage: attack.simplify
    inputs: {mesh: embed.mesh}
    params: {ratio: 0.1}
    tag: attack=simplify
  crop:
    stage: attack.crop
    inputs: {mesh: embed.mesh}
    sweep: {fraction: [0.5, 0.7]}
    tag: attack=crop
  remesh:
    stage: attack.remesh
    inputs: {mesh: embed.mesh}
    sweep: {relative: [1.0, 2.0]}
    tag: attack=remesh
  marching_cubes:
    stage: attack.marching-cubes
    inputs: {mesh: embed.mesh}
    sweep: {resolution: "${marching_cubes}"}
    tag: attack=marching-cubes
  scan:
    stage: attack.scan
    inputs: {mesh: embed.mesh}
    params: {reconstruction: "${scan_reconstruction}"}
    tag: attack=scan
  combined_remesh:
    stage: attack.remesh
    inputs: {mesh: embed.mesh}
    tag: attack=combined
  combined_similarity:
    stage: attack.similarity
    inputs: {mesh: combined_remesh}
    params: {seed: 5}
  combined:
    stage: attack.noise
    inputs: {mesh: combined_similarity}
    params: {intensity: 0.002}
  # ---- verification ----
  align:
    stage: register.align
    inputs:
      suspect: [embed.mesh, noise, smooth, taubin, quantize, simplify, crop, remesh, marching_cubes, scan, combined]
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
