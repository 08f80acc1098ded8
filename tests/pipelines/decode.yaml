pipeline: decode
description: Read a .mmz file back (the source stage of the compressed format) and write it as PLY.
params:
  path: model.mmz
nodes:
  source: {stage: compress.decode, params: {path: "${path}"}}
  write: {stage: io.write, inputs: {mesh: source}, params: {path: "{name}-decoded.ply"}}
