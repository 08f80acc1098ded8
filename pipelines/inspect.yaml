pipeline: inspect
description: >
  Report whether and how a mesh will take a watermark: topology, repairs, spherical map
  diagnostics and sampling level. What `meshmark inspect` runs.
params:
  input: synthetic
  parameterizer: cmcf
nodes:
  source:
    stage: io.read
    params: {paths: ["${input}"]}
  inspect:
    stage: mesh.inspect
    inputs: {mesh: source}
    params: {parameterizer: "${parameterizer}"}
