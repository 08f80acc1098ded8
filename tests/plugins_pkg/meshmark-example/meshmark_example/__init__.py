"""An example third-party plugin: adds ``attack.bulge``, a radial bulge of the mesh.

This is all a plugin needs: stages decorated with ``@flow.stage`` and one ``@hookimpl``.
"""


from meshmark.flow import hookimpl, stage


@stage("attack.bulge", "example")
def bulge(mesh, *, amount: float = 0.01):
    """Push every vertex away from the centroid by ``amount`` × its distance (a plugin's attack)."""
    centre = mesh.V.mean(axis=0)
    V = centre + (mesh.V - centre) * (1.0 + amount)
    return mesh.replace(V=V, meta={"attack": {"name": "bulge", "amount": amount}})


@hookimpl
def meshmark_register_stages(registry):
    registry.add(bulge)
