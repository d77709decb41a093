// The console's REST API as the pages call it: one request function with the bearer
// token, the sentence that explains a refused request, the vocabulary the forms are
// built from (GET /api/vocabulary), and polling that never overlaps itself.

export class Unauthorized extends Error {}

// A client sending `token()` as its bearer token (none while that is empty). On a 401
// it calls `onUnauthorized` when given, and throws Unauthorized instead of returning.
export function client({ token = () => "", onUnauthorized = null } = {}) {
  async function request(method, path, body, { keepalive = false } = {}) {
    const headers = {};
    const bearer = token();
    if (bearer) headers.Authorization = `Bearer ${bearer}`;
    if (body !== undefined) headers["Content-Type"] = "application/json";
    const response = await fetch(path, {
      method, headers, keepalive, body: body === undefined ? undefined : JSON.stringify(body),
    });
    if (response.status === 401 && onUnauthorized) {
      onUnauthorized(response);
      throw new Unauthorized("not logged in");
    }
    return response;
  }
  return {
    get: (path) => request("GET", path),
    post: (path, body, options) => request("POST", path, body, options),
    put: (path, body) => request("PUT", path, body),
  };
}

// A readable sentence from an error response: the fields a 422 names, else its detail.
export async function problemText(response) {
  let body = null;
  try { body = await response.json(); } catch { /* not JSON */ }
  if (response.status === 422 && body && Array.isArray(body.errors)) {
    return "Please check: " + body.errors.map((e) => `${e.field} (${e.message})`).join("; ");
  }
  if (body && typeof body.detail === "string") return body.detail;
  if (response.status >= 500) return "The console hit an internal error. Please try again.";
  return `The request failed (${response.status}).`;
}

let words = null;

// The console's vocabulary (behaviours, rating scale, scene types, the forms' bounds),
// fetched once per page.
export function vocabulary() {
  words ||= fetch("/api/vocabulary").then((response) => {
    if (!response.ok) throw new Error(`the vocabulary could not be read (${response.status})`);
    return response.json();
  }).catch((error) => {
    words = null;  // the next call asks again
    throw error;
  });
  return words;
}

// Calls `refresh` now, then again `periodMs` after each call has finished, so that two
// calls never overlap however slowly the console answers (setInterval would stack
// them). `refresh` may return another delay in milliseconds for the next call, or
// false to stop. Returns { stop }.
export function repeat(refresh, periodMs) {
  let handle = null;
  let stopped = false;
  async function run() {
    let wait = periodMs;
    try {
      const next = await refresh();
      if (next === false) stopped = true;
      else if (typeof next === "number") wait = next;
    } finally {
      if (!stopped) handle = setTimeout(run, wait);
    }
  }
  run();
  return {
    stop() {
      stopped = true;
      clearTimeout(handle);
    },
  };
}
