#!/bin/bash
# 10^6-row HNSW bench: viewdex (run "hnsw"), FAISS and hnswlib on the same vectors.
set -u
D=/var/tmp/bench-1e6
BIN=/tmp/viewdex-bench
PY=/tmp/benchvenv/bin/python
EFS=16,32,64,128,256,512,1024
Q=1000
cd $D
stamp() { while IFS= read -r l; do printf '%s %s\n' "$(date +%H:%M:%S)" "$l"; done; }
{ date; uptime; } > uptime-start.txt
python3 monitor.py $D/monitor.log $D/STOP &
MON=$!
# The full bench: f32 with HNSW (ef sweep), then f16 / i8 exact.
( /usr/bin/time -v $BIN bench --sizes 1000000 --hnsw-max-size 1000000 --queries $Q --ef $EFS \
    --dtype f32,f16,i8-row,i8-shard --out $D/hnsw 2>&1; echo "exit $?" ) | stamp > hnsw.log &
A=$!
# The same vectors, queries and ground truth, exact only, so the references can start at once.
( /usr/bin/time -v $BIN bench --sizes 1000000 --hnsw-max-size 100000 --queries $Q --ef $EFS \
    --dtype f32 --out $D/exact 2>&1; echo "exit $?" ) | stamp > exact.log
mkdir -p ref
python3 - <<'PY'
import json
d = json.load(open("/var/tmp/bench-1e6/exact/dataset.json"))
for s in d["sizes"]:
    s["hnsw"] = True   # the graph was built by the "hnsw" run; the vectors are the same
json.dump(d, open("/var/tmp/bench-1e6/ref/dataset.json", "w"), indent=2)
PY
( /usr/bin/time -v $PY -u bench_reference.py ref --libs faiss --out ref/faiss.csv 2>&1; echo "exit $?" ) | stamp > faiss.log &
F=$!
( /usr/bin/time -v $PY -u bench_reference.py ref --libs hnswlib --skip-flat-above 0 --out ref/hnswlib.csv 2>&1; echo "exit $?" ) | stamp > hnswlib.log &
H=$!
wait $A $F $H
{ date; uptime; } > uptime-end.txt
touch STOP
wait $MON
echo done > DONE
