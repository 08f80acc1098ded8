pipeline: domains
description: >
  The carrier domains side by side on one mesh: the spherical domain (domain.carrier:sphere) and
  the spectral domain (domain.carrier:spectral, on the mesh prepared as it is), each marked by the
  spread embedder and read back by the shared extractor.
secrets: [key]
params:
  key: test-key-for-domains
nodes:
  source: {stage: io.synthetic, params: {level: 4}}
  prepare_sphere: {stage: mesh.prepare, inputs: {mesh: source}, params: {domain: sphere}}
  prepare_spectral: {stage: mesh.prepare, inputs: {mesh: source}, params: {domain: spectral}}
  sphere: {stage: domain.carrier, impl: sphere, inputs: {prepared: prepare_sphere}}
  spectral: {stage: domain.carrier, impl: spectral, inputs: {prepared: prepare_spectral}}
  payload: {stage: watermark.payload, params: {message: "ACME-042"}}
  on_sphere: {stage: watermark.embed, impl: spread, inputs: {coefficients: sphere, prepared: prepare_sphere,
                                                             payload: payload}, params: {key: "${key}"}, tag: domain=sphere}
  on_spectral: {stage: watermark.embed, impl: spread, inputs: {coefficients: spectral, prepared: prepare_spectral,
                                                               payload: payload}, params: {key: "${key}"}, tag: domain=spectral}
  extract: {stage: watermark.extract, inputs: {suspect: [on_sphere.mesh, on_spectral.mesh],
                                               record: [on_sphere.record, on_spectral.record],
                                               expected: [on_sphere, on_spectral]}, params: {key: "${key}"}}
  row: {stage: watermark.row, inputs: {extraction: extract}}
  rows: {stage: report.jsonl, inputs: {row: row}}
