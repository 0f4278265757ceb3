"""Every difference between two results.json of `lde experiment` (or any two JSON files): each path
whose value differs, was added or removed, one line each, then the count.

    python3 scripts/analysis/compare_results.py before/results.json after/results.json

Used for docs/results.md's "Refactors that change no number" (issue 26)."""
import json, sys
a = json.load(open(sys.argv[1])); b = json.load(open(sys.argv[2]))
n = 0
def diff(x, y, path=''):
    global n
    if type(x) != type(y):
        print('TYPE', path, repr(x)[:90], repr(y)[:90]); n += 1; return
    if isinstance(x, dict):
        for k in list(x) + [k for k in y if k not in x]:
            if k not in x: print('ADDED', path + '.' + k, repr(y[k])[:120]); n += 1
            elif k not in y: print('REMOVED', path + '.' + k); n += 1
            else: diff(x[k], y[k], path + '.' + k)
    elif isinstance(x, list):
        if len(x) != len(y): print('LEN', path, len(x), len(y)); n += 1
        for i, (u, v) in enumerate(zip(x, y)): diff(u, v, f'{path}[{i}]')
    elif x != y:
        print('DIFF', path, repr(x)[:110], '->', repr(y)[:110]); n += 1
diff(a, b)
print(n, 'differences')
