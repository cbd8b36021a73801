"""AV Studio server: REST API, viser scenes and the `avstudio` command line."""
