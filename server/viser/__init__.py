"""The viser side: the per-session 3D tabs, their panels and the gate of the loopback port.
Imports `server.core`, never `server.web`."""
