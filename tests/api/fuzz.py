"""A small schema-driven fuzzer for the API: random requests from the OpenAPI document.

For every operation it draws path and query parameters and a JSON (or form) body from the
operation's schema, most of them valid and some of them broken on purpose (wrong types,
out-of-range and non-finite numbers, long and odd strings, missing and extra keys, bodies
that are not JSON), and sends them as an authenticated client. Seeded: a failure prints
the seed and the request, which replays it.
"""

from __future__ import annotations

import json
import random
import string
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import quote

import httpx

__all__ = ["KNOWN_BUGS", "Finding", "Fuzzer", "known_bug", "operations", "tame"]

NASTY: list[Any] = [
    None, "", " ", "nan", "NaN", "inf", "-Infinity", "1e400", 0, -1, -0.0, 1, 2**31, 2**63, -(2**63), 10**30,
    1e308, -1e308, 5e-324, True, False, [], {}, [None], {"": None}, "a" * 5000, "\u0000", "\U0001f4a5",
    "' OR 1=1 --", "../../etc/passwd", "%00", "{}", "[]", "null", 3.14159, "0x10",
]  # fmt: skip
WORDS = ["force_n", "force_ref_n", "command_v", "spool_v", "test_position_mm", "time_s", "nope", "", "admin", "sine", "table"]


def operations(schema: dict) -> list[tuple[str, str, dict]]:
    return [(method.upper(), path, op) for path, ops in schema["paths"].items() for method, op in ops.items()]


@dataclass
class Finding:
    method: str
    url: str
    body: Any
    status: int | None
    text: str

    def __str__(self) -> str:
        body = self.body if isinstance(self.body, (str, bytes)) else json.dumps(self.body)
        return f"{self.method} {self.url} body={str(body)[:600]!s} -> {self.status}: {self.text[:600]}"


#: Bugs reported and not fixed yet: (what, does this finding show it). Findings that match
#: are counted apart, so the fuzzer keeps looking for others; each such bug has its own test.
#: (Empty: the out-of-range ids and the strings PostgreSQL cannot store were fixed.)
KNOWN_BUGS: list[tuple[str, Callable[[Finding], bool]]] = []


def known_bug(finding: Finding) -> str | None:
    """The known bug a finding is an instance of, if any."""
    return next((what for what, shows in KNOWN_BUGS if finding.status == 500 and shows(finding)), None)


def tame(body: Any, max_duration_s: float) -> Any:
    """``body`` with every duration and table time cut to ``max_duration_s``.

    A prediction of an hour-long profile takes seconds (test_heartbeat.py covers that it no
    longer starves the heartbeats); the fuzzer keeps to short profiles to stay quick.
    """
    if isinstance(body, dict):
        out = {k: tame(v, max_duration_s) for k, v in body.items()}
        if (
            isinstance(out.get("duration_s"), (int, float))
            and not isinstance(out["duration_s"], bool)
            and out["duration_s"] > max_duration_s
        ):
            out["duration_s"] = max_duration_s
        if out.get("type") == "table" and isinstance(out.get("points"), list):
            out["points"] = [
                [min(p[0], max_duration_s), *p[1:]]
                if isinstance(p, list) and p and isinstance(p[0], (int, float)) and not isinstance(p[0], bool)
                else p
                for p in out["points"]
            ]
        return out
    if isinstance(body, list):
        return [tame(v, max_duration_s) for v in body]
    return body


@dataclass
class Fuzzer:
    schema: dict
    rng: random.Random
    bad_probability: float = 0.15
    max_duration_s: float = 30.0
    ids: dict[str, list] = field(default_factory=lambda: {"profile_id": [1, 2, 7], "run_id": []})

    # --- values from schemas --------------------------------------------------------

    def resolve(self, node: dict) -> dict:
        while "$ref" in node:
            name = node["$ref"].rsplit("/", 1)[1]
            node = self.schema["components"]["schemas"][name]
        return node

    def nasty(self) -> Any:
        return self.rng.choice(NASTY)

    def value(self, node: dict, depth: int = 0) -> Any:
        node = self.resolve(node)
        if self.rng.random() < self.bad_probability / (1 + depth):
            return self.nasty()
        for key in ("oneOf", "anyOf"):
            if key in node:
                return self.value(self.rng.choice(node[key]), depth + 1)
        if "allOf" in node:
            merged: dict = {}
            for part in node["allOf"]:
                merged.update(self.resolve(part))
            return self.value(merged, depth + 1)
        if "const" in node:
            return node["const"]
        if "enum" in node:
            return self.rng.choice(node["enum"])
        kind = node.get("type")
        if isinstance(kind, list):
            kind = self.rng.choice(kind)
        if kind == "object" or "properties" in node:
            return self.obj(node, depth)
        if kind == "array":
            return self.array(node, depth)
        if kind == "string":
            return self.string(node)
        if kind == "integer":
            return int(self.number(node, integer=True))
        if kind == "number":
            return self.number(node)
        if kind == "boolean":
            return self.rng.random() < 0.5
        if kind == "null":
            return None
        return self.rng.choice([1, "x", 0.5, None, True])  # anything goes

    def obj(self, node: dict, depth: int) -> dict:
        props = node.get("properties", {})
        required = set(node.get("required", []))
        out = {}
        for name, sub in props.items():
            if name in required or self.rng.random() < 0.5:
                if name in required and self.rng.random() < self.bad_probability / 3:
                    continue  # drop a required key now and then
                out[name] = self.value(sub, depth + 1)
        extra = node.get("additionalProperties")
        if isinstance(extra, dict) and self.rng.random() < 0.5:
            for _ in range(self.rng.randint(1, 3)):
                out[self.rng.choice(WORDS) or "k"] = self.value(extra, depth + 1)
        if self.rng.random() < self.bad_probability / 2:
            out[self.rng.choice(["bogus", "__proto__", "extra", ""])] = self.nasty()
        return out

    def array(self, node: dict, depth: int) -> list:
        if "prefixItems" in node:
            return [self.value(item, depth + 1) for item in node["prefixItems"]]
        low = node.get("minItems", 0)
        high = min(node.get("maxItems", low + 4), low + 4)
        if self.rng.random() < 0.05:
            high = low + 60
        items = node.get("items", {})
        return [self.value(items, depth + 1) for _ in range(self.rng.randint(low, max(low, high)))]

    def string(self, node: dict) -> str:
        low, high = node.get("minLength", 0), min(node.get("maxLength", 24), 64)
        if node.get("pattern", "").startswith("^[A-Za-z0-9_.@-]"):
            alphabet = string.ascii_letters + string.digits + "_.@-"
        else:
            alphabet = string.ascii_letters + string.digits + " _-.,:/ü€"
        if self.rng.random() < 0.3:
            return self.rng.choice(WORDS)[: high or None] if high >= low else ""
        return "".join(self.rng.choice(alphabet) for _ in range(self.rng.randint(low, max(low, high))))

    def number(self, node: dict, integer: bool = False) -> float:
        low = node.get("minimum", node.get("exclusiveMinimum"))
        high = node.get("maximum", node.get("exclusiveMaximum"))
        choices = [0, 1, -1, 0.5, 2.0, 1000.0, 1e6]
        if low is not None:
            choices += [low, low + 1e-9, low + 1]
        if high is not None:
            choices += [high, high - 1e-9, high / 2]
        if low is not None and high is not None:
            choices += [self.rng.uniform(low, high) for _ in range(3)]
        if integer:
            choices += [2**31 - 1, 2**31, 2**63 - 1, 2**63]
        value = self.rng.choice(choices)
        return round(value) if integer else float(value)

    # --- profiles that pass validation, to reach the code behind it --------------

    def segment(self, max_duration: float) -> dict:
        duration = round(self.rng.choice([0.001, 0.05, 0.5, 1.0, 2.0, self.rng.uniform(0.01, max_duration)]), 3) or 0.001
        kind = self.rng.choice(["hold", "ramp", "step", "sine", "chirp", "multisine", "table"])
        level = lambda: self.rng.choice([0.0, 100.0, -2000.0, 5000.0, self.rng.uniform(-10000, 10000)])
        hz = lambda: self.rng.choice([0.01, 0.1, 1.0, 5.0, 50.0, 200.0, self.rng.uniform(0.01, 200)])
        if kind == "hold":
            return {"type": "hold", "duration_s": duration, **({"value": level()} if self.rng.random() < 0.7 else {})}
        if kind == "ramp":
            return {"type": "ramp", "duration_s": duration, "to": level()}
        if kind == "step":
            return {"type": "step", "duration_s": duration, "value": level()}
        if kind == "sine":
            return {"type": "sine", "duration_s": duration, "amplitude": level(), "freq_hz": hz(), "phase_deg": self.rng.uniform(-720, 720)}
        if kind == "chirp":
            return {
                "type": "chirp",
                "duration_s": duration,
                "amplitude": level(),
                "start_hz": hz(),
                "end_hz": hz(),
                "sweep": self.rng.choice(["linear", "logarithmic"]),
            }
        if kind == "multisine":
            count = self.rng.choice([1, 2, 5, 50, 200])
            amplitude = 10000.0 / count
            return {
                "type": "multisine",
                "duration_s": duration,
                "components": [{"amplitude": amplitude, "freq_hz": hz()} for _ in range(count)],
            }
        points, t = [[0.0, level()]], 0.0
        for _ in range(self.rng.choice([1, 2, 10, 500])):
            t = round(t + self.rng.choice([0.001, 0.01, 0.3]), 6)
            points.append([t, level()])
        return {"type": "table", "points": points, **({"duration_s": t + 0.5} if self.rng.random() < 0.5 else {})}

    def profile(self) -> dict:
        mode = "force" if self.rng.random() < 0.85 else "open_loop"
        reference = [self.segment(5.0) for _ in range(self.rng.randint(1, 3))]
        if mode == "open_loop":
            for seg in reference:  # volts: scale force-sized levels down
                for key in ("value", "to", "amplitude"):
                    if key in seg:
                        seg[key] = max(-5.0, min(5.0, seg[key] / 2000))
                for comp in seg.get("components", []):
                    comp["amplitude"] = 5.0 / len(seg["components"])
                if seg["type"] == "table":
                    seg["points"] = [[t, max(-5.0, min(5.0, v / 2000))] for t, v in seg["points"]]
        body = {"name": "fuzz " + self.string({"minLength": 1, "maxLength": 20}), "mode": mode, "reference": reference}
        if self.rng.random() < 0.4:
            body["fade_in_s"] = self.rng.choice([0.0, 0.01, 0.1])
            body["fade_out_s"] = self.rng.choice([0.0, 0.01, 0.1])
        if mode == "force" and self.rng.random() < 0.3:
            body["preload_n"] = self.rng.choice([0.0, 1000.0, -1000.0])
        if self.rng.random() < 0.2:
            total = sum(s.get("duration_s") or s["points"][-1][0] for s in reference)
            body["test_article"] = [{"type": "sine", "duration_s": total, "amplitude": self.rng.choice([0.1, 1.0, 20.0]), "freq_hz": 1.0}]
        return body

    # --- requests -------------------------------------------------------------------

    def path_value(self, name: str, node: dict) -> str:
        pool = self.ids.get(name) or []
        if pool and self.rng.random() < 0.6:
            return quote(str(self.rng.choice(pool)), safe="")
        if self.resolve(node).get("type") == "integer" and self.rng.random() < 0.8:
            return str(self.rng.choice([0, 1, 2, 5, 7, 8, 99, -1, 10**6, 2**31, 2**63]))
        return quote(str(self.rng.choice(["0" * 32, "f" * 32, "x", "..", "a%2Fb", "1e3", "-1", "null", " ", "ü"])), safe="")

    def request(self, method: str, path: str, op: dict) -> dict:
        url = path
        params: dict = {}
        for param in op.get("parameters", []):
            where, name, node = param["in"], param["name"], param.get("schema", {})
            if where == "path":
                url = url.replace("{" + name + "}", self.path_value(name, node))
            elif where == "query" and (param.get("required") or self.rng.random() < 0.6):
                value = self.value(node)
                if name == "channels" and self.rng.random() < 0.6:
                    value = ",".join(self.rng.sample(WORDS, self.rng.randint(1, 3)))
                if name == "amplitudes_n" and self.rng.random() < 0.6:
                    value = ",".join(
                        str(self.rng.choice([1000, 1e5, -5, "nan", "inf", "x", 0, 1e6, 5e-324])) for _ in range(self.rng.randint(1, 60))
                    )
                if value is not None:
                    params[name] = value if not isinstance(value, (dict, list)) else json.dumps(value)
        if self.rng.random() < 0.05:
            params[self.rng.choice(["bogus", "limit", "x"])] = self.nasty()
        request: dict = {"method": method, "url": url, "params": {k: str(v) if not isinstance(v, str) else v for k, v in params.items()}}
        content = (op.get("requestBody") or {}).get("content", {})
        if "application/json" in content:
            node = self.resolve(content["application/json"].get("schema", {}))
            roll = self.rng.random()
            if roll < 0.05:
                request["content"] = self.rng.choice([b"{", b"not json", b"", b"[1,2", b'"\\ud800"', b"\xff\xfe", b"NaN"])
                request["headers"] = {"content-type": "application/json"}
            elif roll < 0.1:
                request["json"] = self.nasty()
            else:
                request["json"] = tame(self.body(path, node), self.max_duration_s)
        elif "application/x-www-form-urlencoded" in content:
            node = self.resolve(content["application/x-www-form-urlencoded"]["schema"])
            form = self.obj(node, 0)
            request["data"] = {k: ("" if v is None else str(v)) for k, v in form.items()}
        return request

    def body(self, path: str, node: dict) -> Any:
        title = node.get("title", "")
        valid = self.rng.random() < 0.5
        if title == "Profile" and valid:
            return self.profile()
        if title in ("CheckIn", "RunIn") and valid:
            out: dict = {"profile": self.profile()}
            if title == "CheckIn" and self.rng.random() < 0.5:
                out["margin_fraction"] = self.rng.choice([0.0, 0.1, 0.99, 1.0, -0.1])
            if title == "RunIn" and self.rng.random() < 0.3:
                out["allow_saturation"] = True
            return out
        return self.value(node)

    def remember(self, response: httpx.Response) -> None:
        """Ids from successful answers become path parameters of later requests."""
        if response.status_code >= 300 or "json" not in response.headers.get("content-type", ""):
            return
        try:
            body = response.json()
        except ValueError:
            return
        for item in body if isinstance(body, list) else [body]:
            if isinstance(item, dict) and "id" in item:
                key = "run_id" if isinstance(item["id"], str) else "profile_id"
                if item["id"] not in self.ids[key]:
                    self.ids[key].append(item["id"])
