// The REST client's pure parts: the server's refusal as a sentence, and same-origin page URLs.
import assert from "node:assert/strict";
import { test } from "node:test";

import { ApiError, detailText, errorText, viserSessionUrl, xrSessionUrl } from "../js/api.js";

const PAGE = "http://127.0.0.1:8000/queue.html";

test("detailText gives the server's detail, FastAPI's 422 list joined by field", () => {
  assert.equal(detailText({ detail: "fault f1 is claimed" }, 409), "fault f1 is claimed");
  assert.equal(detailText(null, 502), "the server answered 502");
  assert.equal(detailText({}, 500), "the server answered 500");
  const invalid = {
    detail: [
      { loc: ["body", "operator"], msg: "Field required" },
      { loc: ["query", "limit"], msg: "must be positive" },
    ],
  };
  assert.equal(detailText(invalid, 422), "operator: Field required; query.limit: must be positive");
  assert.equal(detailText({ detail: { code: 7 } }, 400), '{"code":7}');
});

test("errorText prefers the server's detail", () => {
  assert.equal(errorText(new ApiError(404, "no such session")), "no such session");
  assert.equal(errorText(new Error("offline")), "offline");
  assert.equal(new ApiError(401, "token missing").message, "401: token missing");
});

test("viserSessionUrl moves viser's URL onto this page's origin and names the session", () => {
  const session = { id: "s 1", viser_url: "http://localhost:8000/viser/" };
  assert.equal(viserSessionUrl(session, PAGE), "http://127.0.0.1:8000/viser/?session=s+1");
  const named = { id: "s1", viser_url: "http://localhost:8000/viser/?session=other" };
  assert.equal(viserSessionUrl(named, PAGE), "http://127.0.0.1:8000/viser/?session=other");
  assert.throws(() => viserSessionUrl({ id: "s1" }, PAGE), /without viser/);
});

test("xrSessionUrl: the WebXR client on this origin, optionally with the emulated headset", () => {
  assert.equal(xrSessionUrl({ id: "s1" }, { base: PAGE }), "http://127.0.0.1:8000/xr.html?session=s1");
  const given = { id: "s1", xr_url: "https://studio.local:8443/xr.html?session=s1" };
  assert.equal(
    xrSessionUrl(given, { emulate: true, base: PAGE }),
    "http://127.0.0.1:8000/xr.html?session=s1&emulate=1",
  );
});
