pipeline: extract
description: >
  Read the watermark of a key from a suspect mesh: register it to the record's reference
  (multi-start + trimmed ICP, similarity then affine), resample it at the reference samples by
  closest points, analyse, correlate, decode. What `meshmark extract` runs.
secrets: [key]
params:
  suspect: ""
  record: ""
  key: ""
  threshold: 1.0e-6
  affine: true
nodes:
  source:
    stage: io.read
    params: {paths: ["${suspect}"]}
  record:
    stage: watermark.read-record
    params: {path: "${record}", key: "${key}"}
  align:
    stage: register.align
    inputs: {suspect: source, reference: record.reference}
    params: {allow_affine: "${affine}"}
  extract:
    stage: watermark.extract
    inputs: {suspect: align, record: record}
    params: {key: "${key}", threshold: "${threshold}"}
