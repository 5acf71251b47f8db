"""`make bench` (python -m stages.bench.run): every benchmark as a ratio against the raw
library doing the same work in the same run; results in reports/bench.json.
"""
