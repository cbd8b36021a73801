// Patch a table in place from freshly built rows, so a refresh leaves alone what did not change.
// A rebuilt table redraws the button under the pointer: a click whose mouse-down landed on the
// old button and whose mouse-up lands on its replacement is lost. So a refresh compares each
// fresh node with the one shown and swaps only the nodes that differ (a cell whose age ticked),
// keeping the elements (and the hover, focus and half-done clicks on them) of everything else.

/** What a node shows (tag, classes, data-*, title, disabled, value, src, text, children). */
export function signature(node) {
  if (node.nodeType === 3) return `#${JSON.stringify(node.textContent)}`;
  const kids = [...node.childNodes].map(signature).join(",");
  return `${shallow(node)}[${kids}]`;
}

function shallow(node) {
  return JSON.stringify([
    node.tagName,
    node.className || "",
    { ...node.dataset },
    node.title || "",
    Boolean(node.disabled),
    node.value ?? "",
    node.src ?? "",
    node.colSpan ?? "",
  ]);
}

/** A row's identity: its data-* attributes (`data-fault`, `data-detail-of`, `data-demo`, ...). */
export function keyOf(node) {
  return node.nodeType === 3 ? "#text" : `${node.tagName}${JSON.stringify({ ...node.dataset })}`;
}

const sameKeys = (a, b) => a.length === b.length && a.every((n, i) => keyOf(n) === keyOf(b[i]));

/**
 * Make `old` show what `fresh` shows, touching as little as possible: nothing when they are alike,
 * its children patched one by one when only they differ, else `old` replaced by `fresh`.
 * Returns how many nodes were replaced.
 */
export function patchNode(old, fresh) {
  if (signature(old) === signature(fresh)) return 0;
  const oldKids = [...old.childNodes];
  const freshKids = [...fresh.childNodes];
  const elementsOnly = [...oldKids, ...freshKids].every((n) => n.nodeType === 1);
  if (shallow(old) === shallow(fresh) && elementsOnly && sameKeys(oldKids, freshKids)) {
    return oldKids.reduce((n, child, i) => n + patchNode(child, freshKids[i]), 0);
  }
  old.replaceWith(fresh);
  return 1;
}

/**
 * Show `rows` in `parent` (a tbody): rows of the same identities in the same order are patched
 * in place; a row added, removed or moved rebuilds the list. Returns how many nodes changed.
 */
export function patchRows(parent, rows) {
  const shown = [...parent.children];
  if (!sameKeys(shown, rows)) {
    parent.replaceChildren(...rows);
    return rows.length;
  }
  return shown.reduce((n, row, i) => n + patchNode(row, rows[i]), 0);
}
