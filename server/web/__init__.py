"""The HTTP side: the FastAPI app, its routers, auth, limits, errors, models, the XR socket and
the relay to the loopback viser port. Imports `server.core`, never `server.viser`."""
