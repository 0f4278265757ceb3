#!/usr/bin/env python3
"""Generates malformed input files for scripts/malformed.sh (issue 15: ">= 1 000 generated malformed
files per format through the CLI").

Usage: malformed_gen.py FORMAT --count N --seed S --out DIR [--data tests/fixtures] [--configs configs]
                        [--models models] [--setup DIR]

Writes DIR/inputs/<id>.<ext> and DIR/manifest.tsv, one line per file:
    id  file  target  variant  mutation
`target` is the path, relative to the fixture tree, of the file the input replaces (directory
formats), or "-" (formats read as one file); `variant` says which command reads it (see
malformed.sh); `mutation` says what was done, in words. File i depends only on (seed, format, i):
`--count 50` writes the first 50 files of `--count 1000`, byte for byte.

Python 3 standard library only, on purpose: the VM has Debian's python3 and nothing may come from
PyPI; JSON is parsed with `json`, YAML (no parser in the standard library) is mutated line by line,
which is also what a hand edit or a broken tool does to it; checkpoints are zip archives
(`zipfile`), PCD's binary_compressed is LZF (a small compressor below).
"""
import argparse
import io
import json
import math
import os
import random
import re
import struct
import sys
import warnings
import zipfile

warnings.filterwarnings("ignore", "Duplicate name", UserWarning)  # members given twice, on purpose

# ------------------------------------------------------------------------------------------------
# Hostile values

HUGE_INTS = ["4294967296", "4294967295", "2147483648", "-2147483649", "18446744073709551615",
             "18446744073709551616", "9223372036854775807", "9223372036854775808",
             "-9223372036854775809", "1000000000000", "99999999999999999999999999"]
BAD_NUMBERS = ["NaN", "nan", "Infinity", "-Infinity", "inf", "-inf", "1e400", "-1e400", "1e-400",
               "1e308", "-1e308", "1.7976931348623157e309", "-0", "-0.0", "-1", "0", "1e39", "-1e39",
               "0.5", "3.5", "1e20", "-1e20", "2.5e-324", "0x10", "1_000", "+1", ".5", "5."]
YAML_SCALARS = ["~", "null", "''", '""', "'x'", "yes", "no", "true", "false", "on", ".nan", ".NaN",
                ".inf", "-.inf", "+.inf", ".Inf", "1e400", "-1e400", "0x7fffffff", "0o17", "0b101",
                "1_000", "-1", "0", "-0.0", "1.5", "2.5e-324", "1e308", "abc", "'12'", "!!str 1",
                "!!int x", "!!float abc", "!!binary AAAA", "*nosuchalias", "&anchor 1", "|\n  text",
                ">\n  folded", "\"\\u0000\"", "\"\\xff\"", "[]", "{}", "[1, 2]", "{a: 1}", "[~]",
                "[.nan, .inf, -.inf]", "[1, 2, 3, 4, 5, 6, 7]", "[[1], [2]]", "{? [1]: 2}",
                "'" + "x" * 5000 + "'", "@reserved", "`x`", "%TAG", "- 1", "? x"] + HUGE_INTS
JSON_WRONG_TYPES = ['"str"', '""', "[]", "[1, 2, 3]", "{}", '{"a": 1}', "null", "true", "false",
                    "0", "-1", "1.5", '"1.5"', '"NaN"', "[null]", "[[1, 2], [3]]", '"' + "x" * 5000 + '"',
                    '"\\u0000"', '"\\ud800"', '"../../../etc/passwd"', '"/nonexistent/x"', '"."']
INTERESTING_U32 = [0, 1, 0x7F, 0x80, 0xFF, 0x7FFF, 0x8000, 0xFFFF, 0x7FFFFFFF, 0x80000000,
                   0xFFFFFFFF, 0xFFFFFFFE, 0x10000, 0x100]
FLOAT_SPECIALS = [float("nan"), float("inf"), float("-inf"), 3.4e38, -3.4e38, 1e-45, -0.0, 1e30]


def deep(rng, kind):
    n = rng.choice([100, 1000, 10000, 100000])
    if kind == "json":
        return rng.choice(["[" * n + "]" * n, '{"a":' * n + "1" + "}" * n])
    return rng.choice(["[" * n + "]" * n, "{a: " * n + "1" + "}" * n])


# ------------------------------------------------------------------------------------------------
# Byte-level mutations (every format)

def m_truncate(rng, b):
    if not b:
        return b, "truncate (empty already)"
    k = rng.randrange(0, len(b))
    return b[:k], f"truncate at {k} of {len(b)}"


def m_bitflip(rng, b):
    if not b:
        return b"\x00", "bitflip (empty: one NUL)"
    b = bytearray(b)
    n = rng.choice([1, 1, 1, 2, 3, 8, 32])
    where = []
    for _ in range(n):
        i = rng.randrange(len(b))
        bit = rng.randrange(8)
        b[i] ^= 1 << bit
        where.append(f"{i}.{bit}")
    return bytes(b), "bitflip " + ",".join(where[:8]) + ("..." if n > 8 else "")


def m_insert(rng, b):
    i = rng.randrange(len(b) + 1)
    ins = rng.choice([bytes([rng.randrange(256)]), b"\x00", b"\xff" * 4, b"\n", b'"', b"{", b"[",
                      b"]", b"}", b",", b":", b" ", b"\t", b"#", b"- ", b"\r\n", b"\xef\xbb\xbf",
                      bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))])
    return b[:i] + ins + b[i:], f"insert {len(ins)} bytes at {i}"


def m_delete(rng, b):
    if not b:
        return b, "delete (empty)"
    i = rng.randrange(len(b))
    n = min(len(b) - i, rng.choice([1, 1, 2, 4, 16, 64, 256]))
    return b[:i] + b[i + n:], f"delete {n} bytes at {i}"


def m_duplicate(rng, b):
    if not b:
        return b, "duplicate (empty)"
    i = rng.randrange(len(b))
    n = min(len(b) - i, rng.choice([1, 4, 16, 64, 512]))
    return b[:i + n] + b[i:i + n] + b[i + n:], f"duplicate {n} bytes at {i}"


def m_overwrite_int(rng, b):
    if len(b) < 4:
        return m_insert(rng, b)
    i = rng.randrange(len(b) - 3)
    v = rng.choice(INTERESTING_U32)
    w = struct.pack("<I", v)
    return b[:i] + w + b[i + 4:], f"u32 {v:#x} at {i}"


def m_garbage(rng, b):
    n = rng.choice([0, 1, 16, 4096])
    return bytes(rng.randrange(256) for _ in range(n)), f"replaced by {n} random bytes"


BYTE_MUTATIONS = [m_truncate, m_truncate, m_bitflip, m_bitflip, m_insert, m_delete, m_duplicate,
                  m_overwrite_int]


def byte_mutation(rng, b):
    if rng.random() < 0.02:
        return m_garbage(rng, b)
    return rng.choice(BYTE_MUTATIONS)(rng, b)


# ------------------------------------------------------------------------------------------------
# JSON: parsed, one value changed, written back (also duplicate keys, raw tokens, deep nesting)

class Raw:
    """A token written as is (NaN, 1e400, a deeply nested array, ...)."""

    def __init__(self, text):
        self.text = text


class Dup:
    """An object written with a key twice."""

    def __init__(self, pairs):
        self.pairs = pairs


def dump(v, indent, level=0):
    pad = "\n" + " " * (indent * (level + 1)) if indent else ""
    end = "\n" + " " * (indent * level) if indent else ""
    if isinstance(v, Raw):
        return v.text
    if isinstance(v, Dup):
        items = v.pairs
    elif isinstance(v, dict):
        items = list(v.items())
    else:
        items = None
    if items is not None:
        if not items:
            return "{}"
        return "{" + ",".join(pad + json.dumps(k) + ": " + dump(x, indent, level + 1)
                              for k, x in items) + end + "}"
    if isinstance(v, list):
        if not v:
            return "[]"
        return "[" + ",".join(pad + dump(x, indent, level + 1) for x in v) + end + "]"
    if isinstance(v, float) and not math.isfinite(v):
        return "NaN" if v != v else ("Infinity" if v > 0 else "-Infinity")
    return json.dumps(v)


def json_paths(v, path=()):
    out = [path]
    if isinstance(v, dict):
        for k, x in v.items():
            out += json_paths(x, path + (k,))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            out += json_paths(x, path + (i,))
    return out


def get_at(v, path):
    for p in path:
        v = v[p]
    return v


def set_at(root, path, value):
    if not path:
        return value
    get_at(root, path[:-1])[path[-1]] = value
    return root


def json_mutation(rng, text):
    if rng.random() < 0.2:
        b, what = byte_mutation(rng, text.encode())
        return b, "bytes: " + what
    try:
        doc = json.loads(text)
    except ValueError:
        b, what = byte_mutation(rng, text.encode())
        return b, what
    paths = json_paths(doc)
    # Leaves more often than containers: most bugs are in a value's checks.
    leaves = [p for p in paths if not isinstance(get_at(doc, p), (dict, list))] or paths
    path = rng.choice(leaves if rng.random() < 0.7 else paths)
    where = "/".join(str(p) for p in path) or "(root)"
    old = get_at(doc, path)
    r = rng.random()
    if r < 0.22:
        new = Raw(rng.choice(JSON_WRONG_TYPES))
        what = f"{where}: wrong type {new.text[:40]}"
    elif r < 0.50:
        new = Raw(rng.choice(BAD_NUMBERS + HUGE_INTS))
        what = f"{where}: number {new.text}"
    elif r < 0.56:
        new = Raw(deep(rng, "json"))
        what = f"{where}: nesting {new.text.count('[') + new.text.count('{')} deep"
    elif r < 0.66 and path:
        parent = get_at(doc, path[:-1])
        if isinstance(parent, dict):
            del parent[path[-1]]
            what = f"{where}: key removed"
        else:
            del parent[path[-1]]
            what = f"{where}: array element removed"
        new = None
    elif r < 0.74 and path and isinstance(get_at(doc, path[:-1]), dict):
        parent = get_at(doc, path[:-1])
        pairs = list(parent.items())
        k = path[-1]
        idx = [i for i, (kk, _) in enumerate(pairs) if kk == k][0]
        alt = Raw(rng.choice(JSON_WRONG_TYPES + BAD_NUMBERS))
        pairs.insert(idx + 1, (k, alt))
        set_at(doc, path[:-1], Dup(pairs))
        what = f"{where}: key given twice (second {alt.text[:30]})"
        new = None
    elif r < 0.80 and path and isinstance(get_at(doc, path[:-1]), dict):
        parent = get_at(doc, path[:-1])
        parent[path[-1] + rng.choice(["_", "X", " "])] = parent.pop(path[-1])
        what = f"{where}: key renamed"
        new = None
    elif r < 0.86:
        # An array grown (huge counts) or emptied; a value wrapped in an array.
        container = [p for p in paths if isinstance(get_at(doc, p), list)]
        if container:
            cp = rng.choice(container)
            arr = get_at(doc, cp)
            n = rng.choice([0, 0, 1, 1000, 5000])
            proto = arr[0] if arr else 0
            set_at(doc, cp, [proto] * n if n else [])
            what = f"{'/'.join(str(p) for p in cp) or '(root)'}: array of {n}"
        else:
            new = [old]
            what = f"{where}: wrapped in an array"
            doc = set_at(doc, path, new)
        new = None
    elif r < 0.90:
        doc = Raw(rng.choice(["[]", "{}", "null", '"x"', "1", "", "[{}]", "[null]"]))
        what = f"document replaced by {doc.text or '(nothing)'}"
        new = None
    elif r < 0.94 and isinstance(old, str):
        new = rng.choice(["", old + old, old.upper(), old[:-1], "x" * 10000, "\u00e9\u4e2d",
                          "../" + old, "/" + old, old + "\u0000"])
        what = f"{where}: string changed ({len(new)} chars)"
    elif r < 0.97 and isinstance(old, (int, float)) and not isinstance(old, bool):
        new = rng.choice([old * -1, old * 1e6, old + 1, old - 1, int(old) if isinstance(old, float) else float(old) + 0.5])
        what = f"{where}: {old} -> {new}"
    else:
        b, what2 = byte_mutation(rng, text.encode())
        return b, "bytes: " + what2
    if new is not None:
        doc = set_at(doc, path, new)
    indent = rng.choice([0, 1, 2])
    out = dump(doc, indent).encode()
    if rng.random() < 0.08:
        out, w2 = byte_mutation(rng, out)
        what += "; then " + w2
    return out, what


# ------------------------------------------------------------------------------------------------
# YAML: line by line

KEY_LINE = re.compile(r"^(\s*)(- )?([A-Za-z_][\w.-]*|-?\d+):(\s*)(.*?)(\s+#.*)?$")
FLOW_VAL = re.compile(r"([A-Za-z_]\w*):\s*([^,{}\[\]]+)")


def yaml_mutation(rng, text):
    if rng.random() < 0.2:
        b, what = byte_mutation(rng, text.encode())
        return b, "bytes: " + what
    lines = text.split("\n")
    keyed = [i for i, l in enumerate(lines) if KEY_LINE.match(l) and not l.lstrip().startswith("#")]
    r = rng.random()
    if not keyed or r > 0.93:
        b, what = byte_mutation(rng, text.encode())
        return b, "bytes: " + what
    i = rng.choice(keyed)
    m = KEY_LINE.match(lines[i])
    indent, dash, key, _, value, comment = m.groups()
    dash = dash or ""
    comment = comment or ""
    if r < 0.45:
        # The value replaced: wrong type, hostile number, deep nesting; inside a flow collection,
        # one element.
        if value.startswith(("[", "{")) and rng.random() < 0.6:
            elems = list(FLOW_VAL.finditer(value)) if value.startswith("{") else None
            if elems:
                e = rng.choice(elems)
                new_el = rng.choice(YAML_SCALARS[:60] + HUGE_INTS)
                value2 = value[:e.start(2)] + new_el + value[e.end(2):]
                what = f"line {i + 1} {key}.{e.group(1)}: {new_el[:40]}"
            else:
                parts = value.strip("[]").split(",")
                k = rng.randrange(len(parts))
                op = rng.random()
                if op < 0.6:
                    parts[k] = " " + rng.choice(YAML_SCALARS[:60] + HUGE_INTS)
                    what = f"line {i + 1} {key}[{k}]: {parts[k].strip()[:40]}"
                elif op < 0.8:
                    del parts[k]
                    what = f"line {i + 1} {key}: element {k} removed"
                else:
                    parts += parts * rng.choice([1, 2, 100])
                    what = f"line {i + 1} {key}: {len(parts)} elements"
                value2 = "[" + ",".join(parts) + "]"
        elif rng.random() < 0.08:
            value2 = deep(rng, "yaml")
            what = f"line {i + 1} {key}: nesting {value2.count('[') + value2.count('{')} deep"
        else:
            value2 = rng.choice(YAML_SCALARS)
            what = f"line {i + 1} {key}: {value2[:40]!r}"
        if "\n" in value2:
            value2 = value2.replace("\n", "\n" + indent + "  ")
        lines[i] = f"{indent}{dash}{key}: {value2}{comment}"
    elif r < 0.58:
        # A key removed (with its block, when it opens one).
        j = i + 1
        while j < len(lines) and (not lines[j].strip() or len(lines[j]) - len(lines[j].lstrip()) > len(indent) + len(dash)):
            j += 1
        if value:
            j = i + 1
        del lines[i:j]
        what = f"line {i + 1} {key}: removed"
    elif r < 0.68:
        # A key given twice (with another value).
        v2 = rng.choice(YAML_SCALARS[:50] + [value])
        lines.insert(i + 1, f"{indent}{dash if not dash else '  '}{key}: {v2}")
        what = f"line {i + 1} {key}: given twice (second {v2[:30]!r})"
    elif r < 0.74:
        lines[i] = f"{indent}{dash}{key}{rng.choice(['_', 'x', 'S'])}: {value}{comment}"
        what = f"line {i + 1} {key}: renamed"
    elif r < 0.79:
        lines.insert(i, f"{indent}{'  ' if dash else ''}unknown_key_{rng.randrange(100)}: 1")
        what = f"line {i + 1}: unknown key inserted"
    elif r < 0.84:
        # Indentation broken.
        d = rng.choice([-2, -1, 1, 2, 4])
        lines[i] = (" " * max(0, len(indent) + d)) + lines[i].lstrip()
        what = f"line {i + 1} {key}: indentation {d:+d}"
    elif r < 0.87:
        lines[i] = lines[i].replace(" ", "\t", 1)
        what = f"line {i + 1}: a tab"
    elif r < 0.90:
        # An alias bomb: nine levels of nine references (9^9 nodes when expanded).
        bomb = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
        for k in range(1, 9):
            bomb.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
        if rng.random() < 0.5:
            lines = bomb + lines
            what = "alias bomb prepended"
        else:
            lines = bomb + lines
            lines[i + len(bomb)] = f"{indent}{dash}{key}: *a8"
            what = f"line {i + 1} {key}: alias bomb (9^9)"
    else:
        doc = rng.choice(["", "---", "[]", "~", "x", "{}", "- a\n- b", "--- 1\n--- 2",
                          text + "\n---\n" + text, "\ufeff" + text, text.replace("\n", "\r\n"),
                          text + "\n...\ngarbage: [", "%YAML 9.9\n---\n" + text])
        return doc.encode("utf-8", "surrogatepass"), "document: " + (doc[:30].replace("\n", "\\n") or "(empty)")
    out = "\n".join(lines).encode()
    if rng.random() < 0.06:
        out, w2 = byte_mutation(rng, out)
        what += "; then " + w2
    return out, what


# ------------------------------------------------------------------------------------------------
# Float32 point files (native agent_<id>.bin: x y z i; V2X-Sim sweeps: x y z i ring)

def points_mutation(rng, b, stride):
    n = len(b) // 4
    r = rng.random()
    if r < 0.3 and n:
        b = bytearray(b)
        k = rng.choice([1, 1, 2, n])
        for _ in range(k):
            j = rng.randrange(n)
            struct.pack_into("<f", b, 4 * j, rng.choice(FLOAT_SPECIALS))
        return bytes(b), f"{k} floats set to NaN/Inf/huge"
    if r < 0.45:
        extra = rng.choice([1, 2, 3, 4, 5, 7, stride * 4, stride * 4 * 1000, stride * 4 * 100000 + 1])
        chunk = bytes(rng.randrange(256) for _ in range(min(extra, 64)))
        return b + (chunk * (extra // len(chunk) + 1))[:extra], f"{extra} bytes appended"
    if r < 0.55:
        return b"", "empty file"
    if r < 0.62:
        pts = rng.choice([1, 1000, 200000])
        return b * pts if b else struct.pack("<f", 1.0) * stride * pts, f"x{pts} points"
    return byte_mutation(rng, b)


# ------------------------------------------------------------------------------------------------
# PCD

def lzf_compress(data):
    """LZF (liblzf's format): literal runs of <= 32 bytes, back-references of 3..264 bytes within
    8 KiB. Greedy, one hash slot per 3-byte prefix."""
    out = bytearray()
    lit = bytearray()
    table = {}
    i, n = 0, len(data)

    def flush():
        while lit:
            chunk = lit[:32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
            del lit[:32]

    while i < n:
        if i + 2 < n:
            key = data[i:i + 3]
            ref = table.get(key)
            table[key] = i
            if ref is not None and 0 < i - ref <= 8192:
                length = 0
                maxlen = min(264, n - i)
                while length < maxlen and data[ref + length] == data[i + length]:
                    length += 1
                if length >= 3:
                    flush()
                    off = i - ref - 1
                    l2 = length - 2
                    if l2 < 7:
                        out.append((l2 << 5) | (off >> 8))
                    else:
                        out.append((7 << 5) | (off >> 8))
                        out.append(l2 - 7)
                    out.append(off & 0xFF)
                    i += length
                    continue
        lit.append(data[i])
        i += 1
    flush()
    return bytes(out)


PCD_FMT = {("F", 4): "<f", ("F", 8): "<d", ("U", 1): "<B", ("U", 2): "<H", ("U", 4): "<I",
           ("U", 8): "<Q", ("I", 1): "<b", ("I", 2): "<h", ("I", 4): "<i", ("I", 8): "<q"}


def parse_ascii_pcd(text):
    head, _, body = text.partition("DATA ascii\n")
    h = {}
    for line in head.splitlines():
        t = line.split()
        if t and not t[0].startswith("#"):
            h[t[0]] = t[1:]
    rows = [list(map(float, l.split())) for l in body.splitlines() if l.strip()]
    return h["FIELDS"], rows


def encode_pcd(rng, names, rows, encoding):
    """A PCD of `rows` (one value per name) with random field types; rgb stays packed U4/F4."""
    fields = []
    for nm in names:
        if nm in ("rgb", "rgba"):
            fields.append((nm, 4, rng.choice(["F", "U"]), 1))
        elif nm in ("x", "y", "z"):
            fields.append((nm, rng.choice([4, 4, 4, 8]), "F", 1))
        else:
            fields.append((nm, *rng.choice([(4, "F"), (8, "F"), (1, "U"), (2, "U"), (4, "I")]), 1))
    if rng.random() < 0.3:
        fields.append(("_", 1, "U", rng.choice([1, 3, 4])))  # padding, as PCL writes
    n = len(rows)
    height = 1
    if n > 1 and n % 2 == 0 and rng.random() < 0.2:
        height = 2
    width = n // height
    hdr = ["# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7",
           "FIELDS " + " ".join(f[0] for f in fields), "SIZE " + " ".join(str(f[1]) for f in fields),
           "TYPE " + " ".join(f[2] for f in fields), "COUNT " + " ".join(str(f[3]) for f in fields),
           f"WIDTH {width}", f"HEIGHT {height}", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}",
           f"DATA {encoding}"]

    def value(f, v):
        t, s = f[2], f[1]
        if t == "F":
            return v
        if f[0] in ("rgb", "rgba"):
            return int(v) & 0xFFFFFFFF if v == v else 0
        lo, hi = (0, 2 ** (8 * s) - 1) if t == "U" else (-2 ** (8 * s - 1), 2 ** (8 * s - 1) - 1)
        return max(lo, min(hi, int(round(v * (255 if abs(v) <= 1 else 1)))))

    full_rows = []
    for r in rows:
        vals = []
        for k, f in enumerate(fields):
            if f[0] == "_":
                vals.append([0] * f[3])
            else:
                vals.append([value(f, r[k] if k < len(r) else 0.0)])
        full_rows.append(vals)
    if encoding == "ascii":
        body = "".join(" ".join(" ".join(repr(x) if isinstance(x, float) else str(x) for x in vs)
                                for vs in row) + "\n" for row in full_rows).encode()
        return ("\n".join(hdr) + "\n").encode() + body, fields
    if encoding == "binary":
        body = b"".join(b"".join(struct.pack(PCD_FMT[(f[2], f[1])], x) for f, vs in zip(fields, row) for x in vs)
                        for row in full_rows)
        return ("\n".join(hdr) + "\n").encode() + body, fields
    cols = b"".join(b"".join(struct.pack(PCD_FMT[(f[2], f[1])], x) for row in full_rows for x in row[k])
                    for k, f in enumerate(fields))
    comp = lzf_compress(cols)
    return ("\n".join(hdr) + "\n").encode() + struct.pack("<II", len(comp), len(cols)) + comp, fields


PCD_KEY_VALUES = {
    "POINTS": HUGE_INTS + ["-1", "0", "1", "NaN", "1e400", "1.5", "", "1 2", "0x10", "+5", " 3"],
    "WIDTH": HUGE_INTS + ["-1", "0", "1", "NaN", "1e400", "2.0", "", "1 1", "1000000"],
    "HEIGHT": HUGE_INTS + ["-1", "0", "2", "NaN", "1e400", "", "4294967296"],
    "SIZE": ["0", "3", "16", "-4", "4294967300", "NaN", "1e400", "", "4 4", "8 8 8 8 8 8 8 8 8"],
    "TYPE": ["X", "f", "FF", "", "U U U U U U U U", "F,F", "0"],
    "COUNT": ["0", "-1", "2147483647", "2147483648", "4294967296", "1000000", "100000000", "NaN",
              "", "1 1 1 1 1 1 1 1 1"],
    "FIELDS": ["", "x y", "y z intensity", "x x y z", "x y z x", "_ _ _", "x y z intensity rgb extra"],
    "DATA": ["", "ascii", "binary", "binary_compressed", "compressed", "ASCII", "binary binary"],
    "VERSION": ["", "0.5", ".7 .7", "NaN"],
    "VIEWPOINT": ["", "0 0 0", "NaN 0 0 1 0 0 0", "1e400 0 0 1 0 0 0", "0 0 0 1 0 0 0 0"],
}


def pcd_mutation(rng, data, fields, encoding):
    head_end = data.find(b"\nDATA ")
    head_end = data.find(b"\n", head_end + 1) + 1 if head_end >= 0 else len(data)
    header = data[:head_end].decode("latin-1")
    body = data[head_end:]
    lines = header.split("\n")
    r = rng.random()
    keyed = [i for i, l in enumerate(lines) if l.split()[:1] and l.split()[0] in PCD_KEY_VALUES]
    if not keyed:
        r = 0.99  # no header left to work on (an earlier mutation broke it): bytes
    if r < 0.35:
        i = rng.choice(keyed)
        key = lines[i].split()[0]
        if key in ("SIZE", "TYPE", "COUNT") and rng.random() < 0.6:
            vals = lines[i].split()[1:]
            k = rng.randrange(len(vals))
            vals[k] = rng.choice(PCD_KEY_VALUES[key]) or "?"
            lines[i] = key + " " + " ".join(vals)
            what = f"{key}[{k}] = {vals[k]}"
        else:
            v = rng.choice(PCD_KEY_VALUES[key])
            lines[i] = (key + " " + v).rstrip()
            what = f"{key} {v!r}"
        return "\n".join(lines).encode("latin-1") + body, "header " + what
    if r < 0.45:
        keyed = [i for i, l in enumerate(lines) if l.strip() and not l.startswith("#")]
        i = rng.choice(keyed)
        op = rng.random()
        if op < 0.4:
            what = f"header line {lines[i].split()[0]} removed"
            del lines[i]
        elif op < 0.7:
            lines.insert(i, lines[i])
            what = f"header line {lines[i].split()[0]} twice"
        elif op < 0.85:
            lines.insert(i, rng.choice(["UNKNOWN 1", "COLUMNS x y z", "# comment", "", "\x00",
                                        "POINTS 1", "DATA ascii"]))
            what = f"header line inserted before {lines[i + 1].split()[0] if lines[i + 1].split() else '?'}"
        else:
            j = rng.choice(keyed)
            lines[i], lines[j] = lines[j], lines[i]
            what = "header lines swapped"
        return "\n".join(lines).encode("latin-1") + body, what
    if r < 0.70:
        if encoding == "ascii":
            rows = body.decode("latin-1").split("\n")
            nonempty = [k for k, l in enumerate(rows) if l.strip()]
            if not nonempty:
                return body + b"1 2 3\n", "ascii line added"
            k = rng.choice(nonempty)
            toks = rows[k].split()
            op = rng.random()
            if op < 0.6:
                t = rng.randrange(len(toks))
                toks[t] = rng.choice(["nan", "inf", "-inf", "NaN", "1e400", "-1e400", "1e39", "256",
                                      "-1", "65536", "4294967296", "18446744073709551616", "0x10",
                                      "1,5", "", "--1", "1e", ".", "+1", "9" * 400])
                what = f"ascii line {k + 1} value {t} = {toks[t]!r}"
            elif op < 0.8:
                del toks[rng.randrange(len(toks))]
                what = f"ascii line {k + 1}: a value fewer"
            else:
                toks.append("1")
                what = f"ascii line {k + 1}: a value more"
            rows[k] = " ".join(toks)
            if rng.random() < 0.2:
                rows.insert(k, rows[k])
                what += "; line twice"
            return data[:head_end] + "\n".join(rows).encode("latin-1"), what
        if encoding == "binary":
            b = bytearray(body)
            off = [0]
            for f in fields:
                off.append(off[-1] + f[1] * f[3])
            stride = off[-1]
            npts = len(b) // stride if stride else 0
            if npts and rng.random() < 0.6:
                fx = [k for k, f in enumerate(fields) if f[2] == "F"]
                k = rng.choice(fx)
                p = rng.randrange(npts)
                f = fields[k]
                struct.pack_into(PCD_FMT[(f[2], f[1])], b, p * stride + off[k], rng.choice(FLOAT_SPECIALS))
                return data[:head_end] + bytes(b), f"binary point {p} field {f[0]} = NaN/Inf/huge"
            return data[:head_end] + body[:rng.randrange(len(body) + 1)], "binary data truncated"
        # binary_compressed: the two size words, or the LZF stream.
        if len(body) >= 8:
            comp, raw = struct.unpack_from("<II", body)
            op = rng.random()
            if op < 0.35:
                c2 = rng.choice([0, 1, comp - 1, comp + 1, 0xFFFFFFFF, 0x7FFFFFFF, raw])
                return data[:head_end] + struct.pack("<I", c2 & 0xFFFFFFFF) + body[4:], f"compressed size {comp} -> {c2}"
            if op < 0.7:
                r2 = rng.choice([0, 1, raw - 1, raw + 1, raw * 2, 0xFFFFFFFF, 0x7FFFFFFF, comp])
                return data[:head_end] + body[:4] + struct.pack("<I", r2 & 0xFFFFFFFF) + body[8:], f"uncompressed size {raw} -> {r2}"
            s, what = m_bitflip(rng, body[8:])
            return data[:head_end] + body[:8] + s, "LZF stream " + what
        return data + b"\x00" * 8, "compressed words appended"
    b, what = byte_mutation(rng, data)
    return b, "bytes: " + what


# ------------------------------------------------------------------------------------------------
# Checkpoints (.pt: a zip of archive/data.pkl, archive/data/<n>, archive/version, ...)

def rezip(members, order=None, compress=False):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as z:
        for name, data in (order or members):
            z.writestr(name, data)
    return buf.getvalue()


def checkpoint_mutation(rng, data):
    r = rng.random()
    if r < 0.25:
        if rng.random() < 0.5:
            k = rng.randrange(len(data))
        else:  # near the end: the central directory
            k = max(0, len(data) - rng.randrange(1, 2048))
        return data[:k], f"torn at {k} of {len(data)}"
    if r < 0.40:
        return m_bitflip(rng, data)
    if r < 0.43:
        return b"", "empty file"
    z = zipfile.ZipFile(io.BytesIO(data))
    members = [(i.filename, z.read(i.filename)) for i in z.infolist()]
    names = [n for n, _ in members]
    if r < 0.50:
        # A foreign zip.
        kind = rng.choice(["random", "pickle", "names", "nested", "deflate", "jar"])
        if kind == "random":
            return rezip([(f"file{k}.txt", bytes(rng.randrange(256) for _ in range(rng.randrange(64))))
                          for k in range(rng.randrange(1, 5))]), "foreign zip (random members)"
        if kind == "pickle":
            import pickle
            obj = rng.choice([{"a": 1}, [1, 2, 3], "x", None, {"lde_kind": "lde-pointpillars"}])
            return rezip([("archive/data.pkl", pickle.dumps(obj, protocol=2)), ("archive/version", b"3\n")]), \
                f"zip with a plain pickle ({type(obj).__name__})"
        if kind == "names":
            return rezip([(n.replace("archive/", "other/", 1), d) for n, d in members]), "zip with another top folder"
        if kind == "nested":
            return rezip([("archive/data.pkl", data)]), "zip holding the checkpoint as data.pkl"
        if kind == "deflate":
            return rezip(members, compress=True), "same members, deflate-compressed"
        return rezip([("META-INF/MANIFEST.MF", b"Manifest-Version: 1.0\n")]), "a jar"
    pick_pkl = [n for n in names if n.endswith("data.pkl")]
    if r < 0.60:
        # data.pkl changed, CRC recomputed (so the change reaches the unpickler).
        n = pick_pkl[0]
        d = dict(members)[n]
        d2, what = byte_mutation(rng, d)
        return rezip([(k, d2 if k == n else v) for k, v in members]), f"data.pkl {what}, CRC fixed"
    if r < 0.72:
        # The config YAML inside data.pkl: a value replaced by one of the same length (pickle framing
        # stays valid), so it reaches config_from_yaml and validate().
        n = pick_pkl[0]
        d = dict(members)[n]
        nums = [m for m in re.finditer(rb"(?<=: )-?[0-9][0-9.e+-]*(?=\n)", d)] + \
               [m for m in re.finditer(rb"(?<=[\[ ])-?[0-9][0-9.]*(?=[,\]])", d)]
        if nums:
            m = rng.choice(nums)
            L = m.end() - m.start()
            cands = [b"nan", b".nan", b".inf", b"-.inf", b"-1", b"0", b"1e400", b"9e99", b"1e-9",
                     b"99999999999", b"[]", b"~", b"x", b"2147483648", b"1e30"]
            c = rng.choice(cands)
            c = (c + b" " * L)[:L] if len(c) <= L else c[:L]
            d2 = d[:m.start()] + c + d[m.end():]
            return rezip([(k, d2 if k == n else v) for k, v in members]), \
                f"config in data.pkl: {m.group().decode()} -> {c.decode().strip()} (same length)"
        d2, what = byte_mutation(rng, d)
        return rezip([(k, d2 if k == n else v) for k, v in members]), f"data.pkl {what}, CRC fixed"
    if r < 0.80:
        # A member removed.
        n = rng.choice(names)
        return rezip([(k, v) for k, v in members if k != n]), f"member {n} removed"
    if r < 0.90:
        # A tensor record resized or replaced (CRC fixed).
        tensors = [n for n in names if "/data/" in n] or names
        n = rng.choice(tensors)
        d = dict(members)[n]
        op = rng.random()
        if op < 0.4:
            d2 = d[:rng.randrange(len(d) + 1)]
            what = f"{n} shortened to {len(d2)} of {len(d)} bytes"
        elif op < 0.6:
            d2 = d + d
            what = f"{n} doubled"
        else:
            d2 = bytearray(d)
            for _ in range(max(1, len(d) // 16) if len(d) >= 4 else 0):
                j = rng.randrange(len(d) // 4)
                struct.pack_into("<f", d2, 4 * j, rng.choice(FLOAT_SPECIALS))
            d2 = bytes(d2)
            what = f"{n}: floats set to NaN/Inf/huge"
        return rezip([(k, d2 if k == n else v) for k, v in members]), what + ", CRC fixed"
    if r < 0.95:
        v = rng.choice([b"", b"1\n", b"2\n", b"4\n", b"1000\n", b"-1\n", b"abc\n", b"3", b"99999999999999999999\n"])
        return rezip([(k, v if k.endswith("/version") else d) for k, d in members]), f"version record {v!r}"
    # Members duplicated or reordered.
    if rng.random() < 0.5:
        n = rng.choice(names)
        return rezip(members + [(n, b"junk")]), f"member {n} twice (second junk)"
    m2 = members[:]
    rng.shuffle(m2)
    return rezip(m2), "members shuffled"


# ------------------------------------------------------------------------------------------------
# The formats

def rel_files(root, suffixes):
    out = []
    for d, _, fs in os.walk(root):
        for f in fs:
            if any(f.endswith(s) for s in suffixes):
                out.append(os.path.relpath(os.path.join(d, f), root))
    return sorted(out)


def read(p):
    with open(p, "rb") as f:
        return f.read()


def gen_pcd(rng, a, i):
    tree = rng.choice(["opv2v", "dair"])
    root = os.path.join(a.data, "io", tree)
    target = rng.choice(rel_files(root, [".pcd"]))
    names, rows = parse_ascii_pcd(read(os.path.join(root, target)).decode())
    if rng.random() < 0.5:  # more points than the fixtures' 2-3
        rows = rows + [[rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(-2, 1)] +
                       [rng.random() if nm not in ("rgb", "rgba") else float(rng.randrange(1 << 24)) for nm in names[3:]]
                       for _ in range(rng.randrange(1, 60))]
    encoding = rng.choice(["ascii", "binary", "binary_compressed"])
    base, fields = encode_pcd(rng, names, rows, encoding)
    out, what = pcd_mutation(rng, base, fields, encoding)
    if rng.random() < 0.1:
        out, w2 = pcd_mutation(rng, out, fields, encoding)
        what += "; " + w2
    return out, target, tree, f"{encoding}: {what}", ".pcd"


def gen_tree(rng, a, rel, suffixes, variants):
    root = os.path.join(a.data, rel)
    target = rng.choice(rel_files(root, suffixes))
    data = read(os.path.join(root, target))
    if target.endswith(".json"):
        out, what = json_mutation(rng, data.decode())
    elif target.endswith(".yaml"):
        out, what = yaml_mutation(rng, data.decode())
    elif target.endswith(".pcd.bin"):
        out, what = points_mutation(rng, data, 5)
    else:
        out, what = points_mutation(rng, data, 4)
    return out, target, rng.choice(variants), what, os.path.splitext(target)[1]


def gen_native(rng, a, i):
    return gen_tree(rng, a, "eval/tiny_native", [".yaml", ".json", ".bin"], ["info", "info", "info", "gt"])


def gen_opv2v(rng, a, i):
    return gen_tree(rng, a, "io/opv2v", [".yaml"], ["info", "info", "info", "convert"])


def gen_v2xsim(rng, a, i):
    return gen_tree(rng, a, "io/v2xsim", [".json", ".pcd.bin"], ["info", "info", "info", "convert"])


def gen_dair(rng, a, i):
    out, target, _, what, ext = gen_tree(rng, a, "io/dair", [".json"], ["x"])
    if target.startswith("vehicle-side/label"):
        v = "vehicle"
    elif target.startswith("infrastructure-side/label"):
        v = "infrastructure"
    elif target.startswith("cooperative/label") or target == "split.json":
        v = "cooperative"
    else:
        v = rng.choice(["info", "cooperative", "vehicle", "infrastructure"])
    return out, target, v, what, ext


def gen_detections(rng, a, i):
    v = rng.choice(["pred", "pred", "gt", "tiny", "labels"])
    base = {"pred": "pred.json", "gt": "gt.json", "tiny": "tiny_pred.json", "labels": "pred.json"}[v]
    out, what = json_mutation(rng, read(os.path.join(a.data, "eval", base)).decode())
    return out, "-", v, f"{base}: {what}", ".json"


def gen_profile(rng, a, i):
    base = rng.choice(["tiny", "tiny", "tiny", "quick"])
    out, what = yaml_mutation(rng, read(os.path.join(a.configs, "profiles", base + ".yaml")).decode())
    return out, "-", "train", f"{base}.yaml: {what}", ".yaml"


def gen_experiment(rng, a, i):
    base = rng.choice(["tiny", "demo", "reduced", "paper"])
    out, what = yaml_mutation(rng, read(os.path.join(a.configs, "experiments", base + ".yaml")).decode())
    return out, "-", "dry-run", f"{base}.yaml: {what}", ".yaml"


def gen_checkpoint(rng, a, i):
    bases = [("pp", os.path.join(a.setup, "pp.pt")), ("cp", os.path.join(a.setup, "cp.pt")),
             ("pp", os.path.join(a.models, "pp_quick_source_setup1.pt")),
             ("cp", os.path.join(a.models, "cp_quick_source.pt"))]
    kind, path = rng.choice(bases)
    out, what = checkpoint_mutation(rng, read(path))
    v = rng.choice(["weights", "weights", f"detect-{kind}"])
    return out, "-", v, f"{os.path.basename(path)}: {what}", ".pt"


def gen_labels(rng, a, i):
    base = rng.choice(["labels_upper.json", "labels_upper.json", "labels_lde.json"])
    out, what = json_mutation(rng, read(os.path.join(a.setup, base)).decode())
    return out, "-", rng.choice(["adapt", "adapt", "eval"]), f"{base}: {what}", ".json"


FORMATS = {"pcd": gen_pcd, "native": gen_native, "detections": gen_detections,
           "profile": gen_profile, "experiment": gen_experiment, "opv2v": gen_opv2v,
           "dair": gen_dair, "v2xsim": gen_v2xsim, "checkpoint": gen_checkpoint,
           "labels": gen_labels}


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("format", choices=sorted(FORMATS))
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--seed", type=int, default=15)
    p.add_argument("--out", required=True)
    p.add_argument("--data", default=os.path.join(here, "..", "tests", "fixtures"))
    p.add_argument("--configs", default=os.path.join(here, "..", "configs"))
    p.add_argument("--models", default=os.path.join(here, "..", "models"))
    p.add_argument("--setup", default="", help="checkpoints and label files made by malformed.sh")
    a = p.parse_args()
    sys.setrecursionlimit(10000)
    inputs = os.path.join(a.out, "inputs")
    os.makedirs(inputs, exist_ok=True)
    with open(os.path.join(a.out, "manifest.tsv"), "w") as man:
        for i in range(a.count):
            rng = random.Random(f"{a.seed}:{a.format}:{i}")
            data, target, variant, what, ext = FORMATS[a.format](rng, a, i)
            name = f"{a.format}-s{a.seed}-{i:05d}{ext}"
            with open(os.path.join(inputs, name), "wb") as f:
                f.write(data)
            what = what.replace("\t", " ").replace("\n", "\\n")
            man.write(f"{i}\t{name}\t{target}\t{variant}\t{what}\n")


if __name__ == "__main__":
    main()
