"""AV Studio server: REST API, viser scenes and the `avstudio` command line.

Three rooms: `server.core` (the domain), `server.web` (HTTP) and `server.viser` (3D tabs);
`server.cli`, `server.serve` and `server.bus_cli` wire them into commands.
"""
