#!/usr/bin/env bash
# lde convert / lde export / --data on the real-dataset fixtures of tests/fixtures/io: exit codes,
# counts, and that an exported OPV2V tree has what OpenCOOD's loaders read (checked with PyYAML
# where python3 has it). Usage: readers_smoke.sh LDE_BINARY TESTS_DATA_DIR
set -u
LDE="$1"
D="$2/io"
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
fail=0

# shellcheck source=lib/check.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/check.bash"

check "convert opv2v"   0 "converted 4 frames \(opv2v\)" -- "$LDE" convert --from opv2v "$D/opv2v" --out "$T/n_opv2v"
check "convert v2xsim"  0 "converted 3 frames \(v2xsim\)" -- "$LDE" convert --from v2xsim "$D/v2xsim" --out "$T/n_v2xsim"
check "convert dair"    0 "converted 3 frames \(dair\)" -- "$LDE" convert --from dair "$D/dair" --out "$T/n_dair" --dair-split "$D/dair/split.json"
check "convert exists"  3 "exists" -- "$LDE" convert --from dair "$D/dair" --out "$T/n_dair"
check "convert again"   0 "converted 3 frames" -- "$LDE" convert --from dair "$D/dair" --out "$T/n_dair" --overwrite --dair-labels vehicle
check "convert wrong"   2 "not a DAIR-V2X-C root" -- "$LDE" convert --from dair "$D/opv2v" --out "$T/x"
check "convert badfmt"  2 "" -- "$LDE" convert --from kitti "$D/opv2v" --out "$T/x"
check "info native"     0 "4 frames" -- "$LDE" info "$T/n_opv2v"
check "info opv2v root" 0 "domain opv2v\): 4 frames" -- "$LDE" info "$D/opv2v"
check "info dair root"  0 "domain dair\): 3 frames" -- "$LDE" info "$D/dair"
check "info v2xsim"     0 "domain v2xsim\): 3 frames" -- "$LDE" info "$D/v2xsim"
check "info --format"   0 "3 frames" -- "$LDE" info "$D/dair" --format dair
check "export opv2v"    0 "exported 4 frames" -- "$LDE" export --to opv2v "$T/n_opv2v" --out "$T/exp"
check "export re-read"  0 "domain opv2v\): 4 frames" -- "$LDE" info "$T/exp"
check "export v2xsim"   0 "exported 3 frames" -- "$LDE" export --to opv2v "$D/v2xsim" --out "$T/exp_v2x"
check "export to kitti" 2 "" -- "$LDE" export --to kitti "$T/n_opv2v" --out "$T/y"

# Malformed input names the file and the key, exit 3.
cp -r "$D/opv2v" "$T/bad_opv2v"
sed -i 's/^lidar_pose:.*$//' "$T/bad_opv2v/train/2021_08_16_22_26_54/650/000068.yaml"
check "bad yaml"        3 "650/000068.yaml: lidar_pose: missing" -- "$LDE" convert --from opv2v "$T/bad_opv2v" --out "$T/z"
test -e "$T/z" && { echo "FAIL bad yaml: left an output directory"; fail=1; }

# What OpenCOOD reads: yaml keys/types (PyYAML must see floats), PCD header and the rgb red byte.
if python3 -c "import yaml" 2>/dev/null; then
  python3 - "$T/exp" <<'PY' >"$T/py" 2>&1
import glob, os, struct, sys, yaml
root = sys.argv[1]
files = sorted(glob.glob(os.path.join(root, "*", "*", "*", "*.yaml")))
assert files, "no yaml files"
for f in files:
    y = yaml.safe_load(open(f))
    assert len(y["lidar_pose"]) == 6 and all(isinstance(v, float) for v in y["lidar_pose"]), f
    for oid, v in (y["vehicles"] or {}).items():
        assert isinstance(oid, int), (f, oid)
        for k in ("location", "center", "extent", "angle"):
            assert len(v[k]) == 3 and all(isinstance(x, float) for x in v[k]), (f, oid, k)
    pcd = open(f[:-5] + ".pcd", "rb").read()
    head, data = pcd.split(b"DATA binary\n", 1)
    fields = head.decode().split("FIELDS ")[1].split("\n")[0].split()
    assert fields == ["x", "y", "z", "intensity", "rgb"], fields
    n = int(head.decode().split("POINTS ")[1].split("\n")[0])
    assert len(data) == n * 20, (f, len(data), n)
    for i in range(n):
        x, y_, z, inten, _ = struct.unpack_from("<5f", data, 20 * i)
        b, g, r, a = data[20 * i + 16: 20 * i + 20]   # Open3D: colour bytes are [b, g, r, 0]
        assert abs(r / 255.0 - min(max(inten, 0.0), 1.0)) <= 0.5 / 255 + 1e-6, (f, i, r, inten)
        assert g == 0 and b == 0 and a == 0
# The ego is the numerically and lexicographically smallest non-negative folder (OpenCOOD sorts names).
for scen in glob.glob(os.path.join(root, "*", "*")):
    names = sorted(d for d in os.listdir(scen) if os.path.isdir(os.path.join(scen, d)))
    vehicles = [d for d in names if int(d) >= 0]
    assert vehicles[0] == str(min(int(d) for d in vehicles)), (scen, names)
print("opencood-compatible", len(files))
PY
  if grep -q "opencood-compatible" "$T/py"; then echo "ok   opencood layout ($(tail -1 "$T/py"))"; else echo "FAIL opencood layout"; sed 's/^/    /' "$T/py"; fail=1; fi
else
  echo "skip opencood layout (python3 without PyYAML)"
fi
exit $fail
