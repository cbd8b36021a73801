// The viser sign-in page (401 for /viser/ without the cookie): trade the token for the cookie.
import { adoptTokenFromUrl, api, getToken, setToken } from "./api.js";

const $ = (sel) => document.querySelector(sel);
const RELOADED_KEY = "avstudio.viser-signin"; // when this tab last reloaded after a sign-in

async function signIn(token) {
  const previous = getToken();
  setToken(token); // api() sends the saved token; a good one stays saved, as on the start page
  try {
    await api("/api/login", { method: "POST" });
  } catch (err) {
    setToken(previous);
    $("#message").textContent = `Not signed in: ${err.detail || err.message}`;
    return;
  }
  window.sessionStorage.setItem(RELOADED_KEY, String(Date.now()));
  window.location.reload(); // the same /viser/?session=... now with the cookie
}

function init() {
  const saved = adoptTokenFromUrl(); // #token=... (kept in this origin's storage) or the saved one
  const last = Number(window.sessionStorage.getItem(RELOADED_KEY) || 0);
  if (Date.now() - last < 10000) {
    // Signed in a moment ago and still refused: the browser did not keep the cookie.
    $("#message").textContent =
      "The studio accepted the token but this browser sent no cookie back (are cookies blocked?).";
  } else if (saved) {
    $("#message").textContent = "Signing in with the saved token…";
    signIn(saved);
  }
  $("#signin").addEventListener("submit", (ev) => {
    ev.preventDefault();
    window.sessionStorage.removeItem(RELOADED_KEY);
    signIn($("#token").value.trim());
  });
}

init();
