"""The OpenAPI tells the truth: schemathesis, every check, with and without the token.

A bounded run here (``EXAMPLES`` cases per operation, a fixed seed); ``make fuzz`` runs the
same with 50 per operation and a fresh seed (bench/fuzz_api.py, figures in
docs/benchmarks.md). What is expected and why: tests/security/fuzz_support.py.
"""

from __future__ import annotations

import httpx
import pytest

from tests.security.conftest import assert_healthy
from tests.security.fuzz_support import clean, run_once

EXAMPLES = 10
SEED = 20261217
# Each valid POST /api/train waits up to 3 s for a trainer service (TrainingClient.submit), and
# the fuzz studio runs none: here it gets a few fuzzed cases only; make fuzz covers it fully.
BOUNDED_TRAIN = """
[[operations]]
include-name = "POST /api/train"
phases.coverage.enabled = false
generation.max-examples = 3
"""
ERROR_MODELS = (
    "#/components/schemas/ErrorResponse",
    "#/components/schemas/ValidationErrorResponse",
)


def _operations(schema: dict):
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            yield f"{method.upper()} {path}", op


def test_every_error_answer_is_documented_with_the_real_schema(studio):
    schema = studio.client.get("/api/openapi.json").json()
    components = schema["components"]["schemas"]
    assert "HTTPValidationError" not in components  # FastAPI's 422, whose detail is a list
    assert components["ErrorResponse"]["properties"]["detail"]["type"] == "string"
    assert components["ValidationErrorResponse"]["properties"]["detail"]["type"] == "string"
    assert schema["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    for name, op in _operations(schema):
        responses = op["responses"]
        for status, answer in responses.items():
            if status.startswith("4"):
                body = answer.get("content", {}).get("application/json", {})
                ref = body.get("schema", {}).get("$ref")
                assert ref in ERROR_MODELS, f"{name} {status}: {answer}"
        if not name.startswith("GET"):  # the token gate answers before any route
            assert op.get("security"), f"{name} changes data: it needs the bearer scheme"
            assert {"401", "403", "413"} <= set(responses), f"{name}: {sorted(responses)}"
        if op.get("security"):
            assert {"401", "403"} <= set(responses), f"{name} is token-gated: {sorted(responses)}"
        if "{" in name:
            assert "404" in responses, f"{name} takes an id: {sorted(responses)}"


def test_a_405_lists_every_method_of_the_path(studio):
    res = studio.client.request("OPTIONS", "/api/sessions/some-id")
    assert res.status_code == 405
    assert set(res.headers["allow"].split(", ")) == {"GET", "HEAD", "DELETE"}
    assert "detail" in res.json()
    # the web pages' mount at / would answer a GET on a POST-only path 404
    assert studio.client.get("/api/login").headers.get("allow") == "POST"
    # a method no route takes is a 405 without the token too (the gate lets it through)
    bare = httpx.put(f"{studio.base_url}/api/demos", content=b"{}", timeout=30)
    assert (bare.status_code, bare.headers.get("allow")) == (405, "GET, HEAD"), bare.text


@pytest.mark.slow
@pytest.mark.parametrize("auth", ["token", "none"])
def test_schemathesis_finds_no_server_error_and_no_spec_violation(studio, auth):
    token = studio.token if auth == "token" else None
    run = run_once(studio.base_url, token, EXAMPLES, SEED, extra_config=BOUNDED_TRAIN)
    figures = {k: v for k, v in run.items() if k != "output"}
    assert clean(run), f"{figures}\n{run['output'][-20000:]}"
    assert run["operations"] >= 40 and run["examples"] >= 40 * EXAMPLES, figures
    assert_healthy(studio)


def test_request_bodies_take_the_types_the_schema_says(studio):
    session = studio.post("/api/sessions", {"mode": "vr", "operator": "typed"})
    base = f"/api/sessions/{session['id']}"
    try:
        for body in ({"seed": False}, {"seed": "3"}, {"seed": 3.5}):
            studio.call("POST", f"{base}/reset", body, expect=422)
        studio.call("POST", f"{base}/autopilot", {"on": 0}, expect=422)
        assert studio.post(f"{base}/reset", {"seed": 3.0})["id"] == session["id"]  # an integer
    finally:
        studio.call("DELETE", base, expect=204)
