pipeline: embedders
description: The paper's embedder and the spread embedder in the spherical-harmonic domain, radial map.
secrets: [key]
params:
  key: test-key-for-embedders
nodes:
  source: {stage: io.synthetic, params: {level: 4}}
  prepare: {stage: mesh.prepare, inputs: {mesh: source}}
  sphere: {stage: parameterize.sphere, impl: radial, inputs: {mesh: prepare.mesh}}
  sample: {stage: sample.sphere, inputs: {sphere: sphere}}
  wavelets: {stage: wavelet.analyze, impl: butterfly, inputs: {sampling: sample}}
  harmonics: {stage: transform.spherical-harmonics, inputs: {sampling: sample}, params: {l_max: 12}}
  payload: {stage: watermark.payload, params: {bits: "0110100111001011"}}
  paper: {stage: watermark.embed, impl: paper, inputs: {coefficients: wavelets, prepared: prepare, payload: payload},
          params: {key: "${key}"}, tag: embedder=paper}
  spread_sh: {stage: watermark.embed, impl: spread, inputs: {coefficients: harmonics, prepared: prepare, payload: payload},
              params: {key: "${key}", ecc: none}, tag: embedder=spread-sh}
  extract: {stage: watermark.extract, inputs: {suspect: [paper.mesh, spread_sh.mesh], record: [paper.record, spread_sh.record],
                                               expected: [paper, spread_sh]}, params: {key: "${key}"}}
  ber: {stage: metric.ber, inputs: {extraction: extract}}
  row: {stage: watermark.row, inputs: {extraction: extract}}
  merged: {stage: report.row, impl: merge, inputs: {first: ber, second: row}, params: {domain: normal}}
  rows: {stage: report.jsonl, inputs: {row: merged}}
