// A minimal document for the view-function tests: elements with children, attributes, dataset,
// text, listeners and simple selectors. Enough to check what a view builds, not a browser.
// `innerHTML` throws: the views build nodes, they never parse markup.

class FakeText {
  constructor(text) {
    this.nodeType = 3;
    this.data = String(text);
    this.parent = null;
  }

  get textContent() {
    return this.data;
  }
}

class FakeElement {
  constructor(tag) {
    this.nodeType = 1;
    this.tagName = tag.toUpperCase();
    this.childNodes = [];
    this.attributes = new Map();
    this.dataset = {};
    this.listeners = new Map();
    this.parent = null;
    this.className = "";
  }

  get children() {
    return this.childNodes.filter((n) => n.nodeType === 1);
  }

  get classList() {
    return this.className.split(/\s+/).filter(Boolean);
  }

  get textContent() {
    return this.childNodes.map((n) => n.textContent).join("");
  }

  set textContent(text) {
    this.replaceChildren(String(text));
  }

  set innerHTML(_html) {
    throw new Error("a view set innerHTML: build nodes with el() instead");
  }

  append(...nodes) {
    for (const node of nodes) {
      const child = typeof node === "string" ? new FakeText(node) : node;
      child.parent?.removeChild(child);
      child.parent = this;
      this.childNodes.push(child);
    }
  }

  replaceChildren(...nodes) {
    for (const child of this.childNodes) child.parent = null;
    this.childNodes = [];
    this.append(...nodes);
  }

  removeChild(child) {
    this.childNodes = this.childNodes.filter((n) => n !== child);
    child.parent = null;
  }

  remove() {
    this.parent?.removeChild(this);
  }

  replaceWith(node) {
    const parent = this.parent;
    if (!parent) return;
    node.parent?.removeChild(node);
    parent.childNodes[parent.childNodes.indexOf(this)] = node;
    node.parent = parent;
    this.parent = null;
  }

  setAttribute(name, value) {
    this.attributes.set(name, String(value));
  }

  getAttribute(name) {
    return this.attributes.has(name) ? this.attributes.get(name) : null;
  }

  hasAttribute(name) {
    return this.attributes.has(name);
  }

  addEventListener(event, listener) {
    if (!this.listeners.has(event)) this.listeners.set(event, []);
    this.listeners.get(event).push(listener);
  }

  /** Call the listeners of `event` (and an `on<event>` property), as a user's action would. */
  dispatch(event, detail = {}) {
    const ev = { type: event, target: this, preventDefault() {}, ...detail };
    for (const listener of this.listeners.get(event) || []) listener(ev);
    if (typeof this[`on${event}`] === "function") this[`on${event}`](ev);
  }

  click() {
    if (!this.disabled) this.dispatch("click");
  }

  /** Every descendant element, depth first. */
  *descendants() {
    for (const child of this.children) {
      yield child;
      yield* child.descendants();
    }
  }

  querySelectorAll(selector) {
    const steps = selector.trim().split(/\s+/).map(parseCompound);
    return [...this.descendants()].filter((node) => matchesPath(node, steps, this));
  }

  querySelector(selector) {
    return this.querySelectorAll(selector)[0] ?? null;
  }
}

// One compound selector: tag, #id, .class and [attr] / [attr="value"] parts, e.g. tr.detail[data-x="1"].
function parseCompound(text) {
  const parts = { tag: null, id: null, classes: [], attrs: [] };
  const re = /^([a-z][a-z0-9]*)|#([\w-]+)|\.([\w-]+)|\[([\w-]+)(?:="([^"]*)")?\]/gi;
  let consumed = 0;
  for (const m of text.matchAll(re)) {
    if (m.index !== consumed) break;
    consumed += m[0].length;
    if (m[1]) parts.tag = m[1].toUpperCase();
    else if (m[2]) parts.id = m[2];
    else if (m[3]) parts.classes.push(m[3]);
    else parts.attrs.push([m[4], m[5]]);
  }
  if (consumed !== text.length) throw new Error(`fake_dom cannot parse the selector ${text}`);
  return parts;
}

function attribute(node, name) {
  if (name.startsWith("data-")) {
    const key = name.slice(5).replace(/-([a-z])/g, (_, c) => c.toUpperCase());
    if (key in node.dataset) return String(node.dataset[key]);
  }
  if (node.hasAttribute(name)) return node.getAttribute(name);
  if (name in node && node[name] !== false && node[name] !== undefined) return String(node[name]);
  return null;
}

function matches(node, parts) {
  if (parts.tag && node.tagName !== parts.tag) return false;
  if (parts.id && node.id !== parts.id) return false;
  if (!parts.classes.every((c) => node.classList.includes(c))) return false;
  return parts.attrs.every(([name, value]) => {
    const actual = attribute(node, name);
    return actual !== null && (value === undefined || actual === value);
  });
}

// Descendant combinators only: the last step is the node, earlier steps are ancestors in order.
function matchesPath(node, steps, root) {
  if (!matches(node, steps.at(-1))) return false;
  let i = steps.length - 2;
  for (let up = node.parent; up && up !== root && i >= 0; up = up.parent) {
    if (matches(up, steps[i])) i -= 1;
  }
  return i < 0;
}

/** A fresh fake document; install it as `globalThis.document` for the duration of a test. */
export function fakeDocument() {
  const body = new FakeElement("body");
  return {
    body,
    createElement: (tag) => new FakeElement(tag),
    createTextNode: (text) => new FakeText(text),
    querySelector: (selector) => body.querySelector(selector),
  };
}

/** Run `fn` with a fake `document` installed, removed again afterwards. */
export function withDocument(fn) {
  const previous = globalThis.document;
  globalThis.document = fakeDocument();
  try {
    return fn(globalThis.document);
  } finally {
    if (previous === undefined) delete globalThis.document;
    else globalThis.document = previous;
  }
}
