// The viser sign-in page (401 for /viser/ without the cookie): trade the token for the cookie.
// `notice` is the page's pure decision; `main()` (viser-signin.html) wires it.
import { adoptTokenFromUrl, api, errorText, getOperator, getToken, setToken } from "./api.js";
import { $ } from "./util.js";

const RELOADED_KEY = "avstudio.viser-signin"; // when this tab last reloaded after a sign-in
const RETRY_WINDOW_MS = 10000;

/**
 * What the page does on arrival: `{ message, signIn }`. Refused again within a few seconds of
 * the reload a sign-in made means the browser kept no cookie; a saved token signs in at once.
 */
export function notice({ lastReloadMs, nowMs, savedToken }) {
  if (nowMs - lastReloadMs < RETRY_WINDOW_MS) {
    return {
      message: "The studio accepted the token but this browser sent no cookie back (are cookies blocked?).",
      signIn: false,
    };
  }
  if (savedToken) return { message: "Signing in with the saved token…", signIn: true };
  return { message: "", signIn: false };
}

async function signIn(token) {
  const previous = getToken();
  setToken(token); // api() sends the saved token; a good one stays saved, as on the start page
  try {
    await api("/api/login", { method: "POST", body: { operator: getOperator() } }); // viser records as them
  } catch (err) {
    setToken(previous);
    $("#message").textContent = `Not signed in: ${errorText(err)}`;
    return;
  }
  window.sessionStorage.setItem(RELOADED_KEY, String(Date.now()));
  window.location.reload(); // the same /viser/?session=... now with the cookie
}

/** Wire the sign-in page: sign in with a saved token, or with the one typed into the form. */
export function main() {
  const saved = adoptTokenFromUrl(); // #token=... (kept in this origin's storage) or the saved one
  const todo = notice({
    lastReloadMs: Number(window.sessionStorage.getItem(RELOADED_KEY) || 0),
    nowMs: Date.now(),
    savedToken: saved,
  });
  if (todo.message) $("#message").textContent = todo.message;
  if (todo.signIn) signIn(saved);
  $("#signin").addEventListener("submit", (ev) => {
    ev.preventDefault();
    window.sessionStorage.removeItem(RELOADED_KEY);
    signIn($("#token").value.trim());
  });
}
