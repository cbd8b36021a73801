"""The studio's domain: sessions, recording, takeover, inference, hand-off, jobs, scenes.

Imports neither `server.web` nor `server.viser` (nor FastAPI, nor viser): both rooms drive it.
"""
