pipeline: transforms
description: Every wavelet scheme and the spherical harmonics, synthesis and resampling back onto the mesh.
params:
  level: 3
nodes:
  source: {stage: io.synthetic, params: {level: "${level}"}}
  prepare: {stage: mesh.prepare, inputs: {mesh: source}}
  sphere: {stage: parameterize.sphere, impl: progressive, inputs: {mesh: prepare.mesh}}
  sample: {stage: sample.sphere, inputs: {sphere: sphere}, params: {level: 4}}
  linear: {stage: wavelet.analyze, impl: linear, inputs: {sampling: sample}, tag: t=linear}
  lifting: {stage: wavelet.analyze, impl: linear-lifting, inputs: {sampling: sample}, tag: t=linear-lifting}
  butterfly: {stage: wavelet.analyze, impl: butterfly, inputs: {sampling: sample}, tag: t=butterfly}
  blifting: {stage: wavelet.analyze, impl: butterfly-lifting, inputs: {sampling: sample}, tag: t=butterfly-lifting}
  harmonics: {stage: transform.spherical-harmonics, inputs: {sampling: sample}, params: {l_max: 8}, tag: t=sh}
  synth: {stage: wavelet.synthesize, inputs: {coefficients: [linear, lifting, butterfly, blifting]}}
  back: {stage: sample.resample-mesh, inputs: {signal: synth}}
  error: {stage: metric.distortion, inputs: {marked: back, reference: prepare.mesh}, params: {samples: 2000}}
  rows: {stage: report.jsonl, inputs: {row: error}}
