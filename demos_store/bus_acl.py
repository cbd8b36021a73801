"""Zenoh access control for the AV Studio key space: who may send and receive what.

Whoever listens (the studio as a peer, or a router) admits only users of its usrpwd
dictionary and applies these rules to every session that connects to it (``default_permission``
deny: anything not listed is dropped). For each user, *ingress* rules say what it may send
into the listening node and *egress* rules what the node may deliver to it, so one rule set
serves both shapes: trainer → studio (the studio's own local traffic is not filtered; only the
trainer's face is) and studio → router ← trainer. Keys (``P`` = prefix; see
``trainer.service_wire`` and ``demos_store.stream``):

=========  =====================================================================================
trainer    sends policies (``P/policy/*``), job statuses (``P/train/progress/*``), replies as
           the service (``P/train/{jobs,cancel,progress}/*``, ``P/policy/*``), the service token
           ``P/@train/service``, and catch-up queries ``P/@demos/*/{index,episodes}``; receives
           demos, reviews, job puts, the studio's queries and catch-up replies.
studio     sends demos (``P/demos/**``), reviews, faults (``P/faults/**``), jobs and cancels
           (``P/train/jobs/*``, ``P/train/cancel/*``), the hand-off poses (``P/robot/**``), its
           store token and catch-up replies; receives policies and job statuses.
robot      (the ROS 2 bridge of the hand-off) receives ``P/robot/**`` only.
=========  =====================================================================================

No one else is admitted, and no one may query the admin space (``@/**``).
"""

from __future__ import annotations

import json

ALL_DIRECTIONS = ("ingress", "egress")


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, object]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": keys,
    }


def _grants(prefix: str) -> dict[str, list[tuple[str, list[str], list[str]]]]:
    """Per user: (flow, messages, key expressions) it is allowed."""
    p = prefix
    service_keys = [f"{p}/train/jobs/*", f"{p}/train/cancel/*", f"{p}/train/progress/*"]
    service_keys.append(f"{p}/policy/*")
    store = [f"{p}/@demos/*/index", f"{p}/@demos/*/episodes"]
    demos_out = [f"{p}/demos/**", f"{p}/reviews/*"]
    studio_puts = [*demos_out, f"{p}/faults/**", f"{p}/train/jobs/*", f"{p}/train/cancel/*"]
    studio_puts.append(f"{p}/robot/**")
    trainer_puts = [f"{p}/policy/*", f"{p}/train/progress/*"]
    token, store_token = f"{p}/@train/service", f"{p}/@demos/*"
    return {
        "trainer": [
            ("ingress", ["put"], trainer_puts),
            ("ingress", ["declare_queryable", "reply"], service_keys),
            ("ingress", ["liveliness_token"], [token]),
            ("ingress", ["query"], store),
            ("ingress", ["declare_subscriber"], [*demos_out, f"{p}/train/jobs/*"]),
            ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], [store_token]),
            ("egress", ["put"], [*demos_out, f"{p}/train/jobs/*"]),
            ("egress", ["query"], service_keys),
            ("egress", ["declare_queryable", "reply"], store),
            ("egress", ["liveliness_token"], [store_token]),
            ("egress", ["declare_subscriber"], trainer_puts),
            ("egress", ["declare_liveliness_subscriber"], [token]),
        ],
        "studio": [
            ("ingress", ["put"], studio_puts),
            ("ingress", ["query"], service_keys),
            ("ingress", ["declare_queryable", "reply"], store),
            ("ingress", ["liveliness_token"], [store_token]),
            ("ingress", ["declare_subscriber"], trainer_puts),
            ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], [token]),
            ("egress", ["put"], trainer_puts),
            ("egress", ["query"], store),
            ("egress", ["reply", "declare_queryable"], service_keys),
            ("egress", ["liveliness_token"], [token]),
            ("egress", ["declare_subscriber"], [*demos_out, f"{p}/train/jobs/*"]),
            ("egress", ["declare_liveliness_subscriber"], [store_token]),
        ],
        "robot": [
            ("ingress", ["declare_subscriber"], [f"{p}/robot/**"]),
            ("egress", ["put"], [f"{p}/robot/**"]),
        ],
    }


def access_control(prefix: str) -> dict[str, object]:
    """The ``access_control`` section of a Zenoh config for key prefix `prefix`."""
    rules, subjects, policies = [], [], []
    for user, grants in _grants(prefix).items():
        ids = []
        for n, (flow, messages, keys) in enumerate(grants):
            ids.append(f"{user}-{n}")
            rules.append(_rule(ids[-1], flow, messages, keys))
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": f"{user}-policy", "rules": ids, "subjects": [user]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_config_json5(dictionary_file: str, prefix: str, listen: str = "tcp/[::]:7447") -> str:
    """A complete ``zenohd`` config: router, usrpwd dictionary, access control, no multicast."""
    config = {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": dictionary_file}}},
        "access_control": access_control(prefix),
    }
    header = "// zenohd config written by `avstudio bus credentials` (demos_store/bus_acl.py)\n"
    return header + json.dumps(config, indent=2) + "\n"
