// The REST API, as the dashboard uses it: JSON in, JSON out, errors as Error(detail).
"use strict";
const api = {
  async request(method, path, body) {
    const opts = { method, headers: {} };
    if (body !== undefined) { opts.headers["Content-Type"] = "application/json"; opts.body = JSON.stringify(body); }
    const r = await fetch(path, opts);
    const text = await r.text();
    let data = null;
    try { data = text ? JSON.parse(text) : null; } catch (e) { data = text; }
    if (!r.ok) throw new Error((data && data.detail) || `${method} ${path}: HTTP ${r.status}`);
    return data;
  },
  get(path) { return this.request("GET", path); },
  post(path, body) { return this.request("POST", path, body); },
  del(path) { return this.request("DELETE", path); },
};
