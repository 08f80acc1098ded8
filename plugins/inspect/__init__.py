"""``mesh.inspect``: will this mesh work, and how? Topology, repairs, map diagnostics, sampling."""
