#!/usr/bin/env python3
"""Seeds and reduced crash inputs for the `checkpoint` fuzz harness (io::check_pt_archive).

A LibTorch checkpoint of even the tiny detector is 1.4 MB, too big for a committed corpus, so the
archives here are written by hand in the layout LibTorch's `torch::serialize` writes: a zip whose
records sit under one folder (`archive/`), stored uncompressed, a protocol-2 `data.pkl` whose
tensors are `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, ...)` over persistent
ids `('storage', torch.FloatStorage, key, 'cpu', numel)`, the storages' bytes in `data/<key>`, a
`constants.pkl` and a `version` record. fuzz/crashes/checkpoint holds the two LibTorch failures of
the malformed-file campaign (docs/reliability.md), reduced to a few hundred bytes each.

    python3 fuzz/make_pt_seeds.py     # rewrites fuzz/corpus/checkpoint and fuzz/crashes/checkpoint
"""
import os
import struct
import zipfile

ROOT = os.path.dirname(os.path.abspath(__file__))


def s(text):  # BINUNICODE
    b = text.encode()
    return b"X" + struct.pack("<I", len(b)) + b


def i(v):  # BININT1 / BININT2 / BININT
    if 0 <= v < 256:
        return b"K" + bytes([v])
    if 0 <= v < 65536:
        return b"M" + struct.pack("<H", v)
    return b"J" + struct.pack("<i", v)


def put(n):  # BINPUT / LONG_BINPUT
    return b"q" + bytes([n]) if n < 256 else b"r" + struct.pack("<I", n)


def tensor(key, numel, size, stride, storage="FloatStorage", offset=0, memo=None):
    pid = b"((" + s("storage") + b"ctorch\n" + storage.encode() + b"\n" + s(key) + s("cpu") + i(numel) + b"tQ"
    shape = b"(" + b"".join(i(x) for x in size) + b"t"
    strides = b"(" + b"".join(i(x) for x in stride) + b"t"
    out = b"ctorch._utils\n_rebuild_tensor_v2\n" + pid + i(offset) + shape + strides
    out += b"\x89ccollections\nOrderedDict\n)Rt" + b"R"
    if memo is not None:
        out += put(memo)
    return out


def module(entries):
    """A LibTorch-style top-level module object with a dict of entries (key → pickle bytes)."""
    body = b"".join(s(k) + v for k, v in entries)
    return b"\x80\x02c__torch__\nModule\nq\x00)\x81}(" + body + b"ub."


def archive(path, pickle, records, constants=b"\x80\x02).", extra=()):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        z.writestr("archive/data.pkl", pickle)
        for name, data in records:
            z.writestr("archive/" + name, data)
        z.writestr("archive/constants.pkl", constants)
        z.writestr("archive/version", b"3\n")
        for name, data in extra:
            z.writestr(name, data)


def floats(n):
    return struct.pack("<%df" % n, *[0.5 * k for k in range(n)])


def main():
    corpus = os.path.join(ROOT, "corpus", "checkpoint")
    crashes = os.path.join(ROOT, "crashes", "checkpoint")
    for d in (corpus, crashes):
        os.makedirs(d, exist_ok=True)
        for f in os.listdir(d):
            os.remove(os.path.join(d, f))

    two = module([("lde_kind", s("lde-pointpillars")), ("lde_format_version", i(1)),
                  ("w", tensor("0", 4, [4], [1], memo=1)),
                  ("b", tensor("1", 6, [2, 3], [3, 1], storage="LongStorage", memo=2))])
    archive(os.path.join(corpus, "two-tensors.pt"), two, [("data/0", floats(4)), ("data/1", bytes(48))])
    # A view: offset 1 into a storage of 8, shape 3 × 2 with strides 1, 3 (last element 1 + 2 + 3 = 6).
    view = module([("v", tensor("0", 8, [3, 2], [1, 3], offset=1))])
    archive(os.path.join(corpus, "view.pt"), view, [("data/0", floats(8))])
    # Memo reuse as LibTorch writes it (BINGET of the rebuild function and the storage type).
    memo = (b"\x80\x02}(" + s("a") + b"ctorch._utils\n_rebuild_tensor_v2\nq\x01((" + s("storage") +
            b"ctorch\nFloatStorage\nq\x02" + s("0") + s("cpu") + i(2) + b"tQK\x00(K\x02t(K\x01t\x89)t" + b"R" +
            s("b") + b"h\x01((" + s("storage") + b"h\x02" + s("1") + s("cpu") + i(1) + b"tQK\x00(K\x01t(K\x01t\x89)tR"
            + b"u.")
    archive(os.path.join(corpus, "memo.pt"), memo, [("data/0", floats(2)), ("data/1", floats(1))])
    archive(os.path.join(corpus, "empty-tensor.pt"), module([("e", tensor("0", 0, [0, 5], [5, 1]))]),
            [("data/0", b"")])

    # Campaign #221: a storage record shortened (CRC consistent) below its declared size.
    archive(os.path.join(crashes, "short-storage-record.pt"), two, [("data/0", floats(2)), ("data/1", bytes(48))])
    # Campaign #740: a memo index of 1 409 286 504 (LibTorch resized its memo table to it: 16 GB).
    huge = two.replace(put(1), b"r" + struct.pack("<I", 1409286504), 1)
    archive(os.path.join(crashes, "huge-memo-index.pt"), huge, [("data/0", floats(4)), ("data/1", bytes(48))])
    # Same class: a tensor whose size and stride reach past its storage.
    past = module([("v", tensor("0", 4, [3], [2]))])
    archive(os.path.join(crashes, "view-past-storage.pt"), past, [("data/0", floats(4))])


if __name__ == "__main__":
    main()
