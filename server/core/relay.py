"""The two headers the HTTP relay (`server.web.viser_proxy`) and the loopback viser port
(`server.viser.gate`) agree on: kept here so neither room imports the other."""

RELAY_HEADER = "X-AVStudio-Relay"  # the relay's secret: only the studio's own relay gets in
SESSION_HEADER = "X-AVStudio-Session"  # set by the relay only: the session the tab's URL names
OPERATOR_HEADER = "X-AVStudio-Operator"  # set by the relay only: who signed this browser in
