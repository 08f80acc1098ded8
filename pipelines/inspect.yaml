pipeline: inspect
description: >
  Report whether and how a mesh will take a watermark: topology, the carrier domain embed
  chooses (domain auto: the sphere for one closed genus-0 part, else the spectral domain), its
  repairs, spherical map diagnostics or spectral samples, and the capacity. What `meshmark
  inspect` runs.
params:
  input: synthetic
  domain: auto
  parameterizer: cmcf
nodes:
  source:
    stage: io.read
    params: {paths: ["${input}"]}
  inspect:
    stage: mesh.inspect
    inputs: {mesh: source}
    params: {domain: "${domain}", parameterizer: "${parameterizer}"}
