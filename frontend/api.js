// Same-origin REST client: the session is the HttpOnly cookie set by POST /auth/token.
export const API = "/api/v1";

export class ApiError extends Error {
  constructor(status, detail, body = null) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
    this.body = body;  // the parsed response, e.g. a 422's detail list with each loc
  }
}

function describe(detail) {
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) return detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
  return JSON.stringify(detail);
}

export async function request(method, path, body, { form = false } = {}) {
  const init = { method, credentials: "same-origin", headers: {} };
  if (body !== undefined) {
    if (form) {
      init.body = new URLSearchParams(body);
    } else {
      init.body = JSON.stringify(body);
      init.headers["Content-Type"] = "application/json";
    }
  }
  const response = await fetch(API + path, init);
  if (response.status === 204) return null;
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!response.ok) throw new ApiError(response.status, describe(data && data.detail !== undefined ? data.detail : data), data);
  return data;
}

export const get = (path) => request("GET", path);
export const post = (path, body) => request("POST", path, body);
export const put = (path, body) => request("PUT", path, body);
export const del = (path) => request("DELETE", path);
