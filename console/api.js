// The public REST API (openapi/openapi.json), and the API key: asked once when the server answers 401,
// kept in sessionStorage (this tab only), sent as a header, never put in a URL.

const KEY = "taskplace.apiKey";

export function apiKey() {
  return sessionStorage.getItem(KEY);
}

export function setApiKey(key) {
  if (key) sessionStorage.setItem(KEY, key);
  else sessionStorage.removeItem(KEY);
}

/** An error answer of the API: `{"error": {"code", "message", "field"?}}` with its HTTP status. */
export class ApiError extends Error {
  constructor(status, body) {
    const e = (body && body.error) || {};
    super(e.message || `HTTP ${status}`);
    this.status = status;
    this.code = e.code || "http_" + status;
    this.field = e.field || null;
  }
}

// Set by the app: shows the key form and resolves with the key typed (or null if dismissed).
let askForKey = async () => null;
export function onKeyNeeded(f) {
  askForKey = f;
}

/**
 * One call. `body` is sent as JSON (a string is sent as it is). A 401 asks for the key (once per failure) and retries with it.
 * Resolves with `{status, headers, data, raw}` (`raw`: the body as sent); rejects with an ApiError.
 */
export async function api(method, path, body, extraHeaders = {}) {
  for (let attempt = 0; attempt < 3; attempt++) {
    const headers = { Accept: "application/json", ...extraHeaders };
    const key = apiKey();
    if (key) headers.Authorization = `Bearer ${key}`;
    const init = { method, headers };
    if (body !== undefined) {
      // JSON unless the caller names another type (a URDF import sends XML).
      headers["Content-Type"] = extraHeaders["Content-Type"] || "application/json";
      init.body = typeof body === "string" ? body : JSON.stringify(body);
    }
    const resp = await fetch(path, init);
    const text = await resp.text();
    let data = null;
    if (text) {
      try {
        data = JSON.parse(text);
      } catch {
        data = text;
      }
    }
    if (resp.status === 401) {
      setApiKey(null);
      const k = await askForKey(key ? "That key was not accepted." : "This server needs an API key.");
      if (!k) throw new ApiError(401, data);
      setApiKey(k);
      continue;
    }
    if (!resp.ok) throw new ApiError(resp.status, data);
    return { status: resp.status, headers: resp.headers, data, raw: text };
  }
  throw new ApiError(401, null);
}

/**
 * Follow a job's events from after `lastId` with an EventSource. The stream is opened with a ticket
 * (the key cannot go into an EventSource, and must never go into a URL); when it breaks — a network
 * failure, the server restarting, the ticket's lifetime (five minutes, `--ticket-ttl`) over — it is reopened with a new ticket
 * from the last event received, so nothing is missed and nothing comes twice. Calls `onEvent(name,
 * id, data)` for each event, in order; stops after the terminal status or `close()`.
 */
export function followEvents(jobId, onEvent, { lastId = 0, onState = () => {} } = {}) {
  let es = null;
  let closed = false;
  let retry = 500;
  const close = () => {
    closed = true;
    if (es) es.close();
  };
  const open = async () => {
    if (closed) return;
    let url;
    try {
      const t = await api("POST", `/v1/jobs/${encodeURIComponent(jobId)}/events/ticket`);
      url = t.data.events_url + (lastId > 0 ? `&after=${lastId}` : "");
    } catch (e) {
      onState("error", e);
      if (e.status === 404 || e.status === 401) return close();
      setTimeout(open, (retry = Math.min(retry * 2, 10000)));
      return;
    }
    if (closed) return;
    es = new EventSource(url);
    es.onopen = () => {
      retry = 500;
      onState("open");
    };
    const handle = (name) => (m) => {
      const id = Number(m.lastEventId);
      // Event ids rise by one in the job's log; anything at or before the last one was seen already.
      if (!(id > lastId)) return;
      lastId = id;
      let data;
      try {
        data = JSON.parse(m.data);
      } catch {
        return;
      }
      onEvent(name, id, data);
      if (name === "status" && ["succeeded", "failed", "cancelled"].includes(data.status)) close();
    };
    for (const name of ["iteration", "k_done", "status"]) es.addEventListener(name, handle(name));
    es.addEventListener("error", () => {
      // EventSource reconnects by itself with Last-Event-ID, but not after an HTTP error (an expired
      // ticket): then start again with a new ticket.
      if (closed) return;
      onState("reconnecting");
      if (es.readyState === EventSource.CLOSED) {
        es = null;
        setTimeout(open, (retry = Math.min(retry * 2, 10000)));
      }
    });
  };
  open();
  return { close, lastId: () => lastId };
}
