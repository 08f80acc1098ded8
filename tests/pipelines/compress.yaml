pipeline: compress
description: Decimation, the MLFF compressor and the .mmz writer.
nodes:
  source: {stage: io.synthetic, params: {level: 4}}
  decimate: {stage: compress.decimate, inputs: {mesh: source}, params: {face_ratio: 0.5}}
  mlff: {stage: compress.mlff, inputs: {mesh: decimate}, params: {face_ratio: 1.0}}
  write: {stage: compress.write, inputs: {mesh: mlff}}
  figures: {stage: metric.compression, inputs: {original: source, compressed: mlff}, params: {samples: 2000}}
  rows: {stage: report.jsonl, inputs: {row: figures}}
