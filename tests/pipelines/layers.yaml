pipeline: layers
description: >
  A layered payload: 256 bits plus a short 32-bit keyed ID on its own 3/16 of the carriers
  (watermark.embed spread, layer_bits 32) on the synthetic shape's 40,962 carriers (on level 5's
  10,242 the layer would be left out: the payload keeps too few chips beside it); noisy copies,
  both layers read.
secrets: [key]
params:
  key: test-key-for-layers
nodes:
  source: {stage: io.synthetic, params: {level: 6}}
  prepare: {stage: mesh.prepare, inputs: {mesh: source}}
  sphere: {stage: parameterize.sphere, impl: cmcf, inputs: {mesh: prepare.mesh}}
  sample: {stage: sample.sphere, inputs: {sphere: sphere}}
  wavelets: {stage: wavelet.analyze, impl: butterfly-lifting, inputs: {sampling: sample}}
  payload: {stage: watermark.payload, params: {bits: "0111010000001011111111010011011000011011100011000000100101011100100101101111100101000011100100010111101010000010111000101001110001111001001110011011110000011111100111111110110010100110100111100011000001011110111001011011011011000101000111110101101100010010"}}
  embed: {stage: watermark.embed, impl: spread, inputs: {coefficients: wavelets, prepared: prepare, payload: payload},
          params: {key: "${key}", layer_bits: 32}}
  noise: {stage: attack.noise, inputs: {mesh: embed.mesh}, sweep: {intensity: [0.002, 0.006]}, tag: attack=noise}
  align: {stage: register.align, inputs: {suspect: noise, reference: prepare.mesh}}
  extract: {stage: watermark.extract, inputs: {suspect: align, record: embed.record, expected: embed},
            params: {key: "${key}"}}
  row: {stage: watermark.row, inputs: {extraction: extract}}
  rows: {stage: report.jsonl, inputs: {row: row}}
