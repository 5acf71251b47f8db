"""Published numbers the report shows beside ours, copied from the two seed documents."""

from __future__ import annotations

# Thesis (seeds/thesis-gaze-assisted-reaching-endpoint.md), Table 5.1, section 5.1: errors in cm of
# the three MLPs; 330 complete reaches, 300 train / 30 test at random.
THESIS_TABLE5_1: dict[str, dict[str, float]] = {
    "Gaze-EE": {"Train (Max) (cm)": 41.2, "Train (Avg) (cm)": 14.3,
                "Test (Max) (cm)": 109.8, "Test (Avg) (cm)": 43.6},
    "Traj-EE": {"Train (Max) (cm)": 7.98, "Train (Avg) (cm)": 1.85,
                "Test (Max) (cm)": 48.3, "Test (Avg) (cm)": 9.1},
    "Gaze, Traj-EE": {"Train (Max) (cm)": 8.4, "Train (Avg) (cm)": 1.98,
                      "Test (Max) (cm)": 37.0, "Test (Avg) (cm)": 14.8},
}

# Seed report (seeds/report-limits-of-hand-motion-prediction.md), Table 3, section 5.2: spectral
# radius of the companion matrix per training setting (all given as approximate, "~").
REPORT_TABLE3: dict[str, dict[str, float]] = {
    "Linear": {"poses1": 1.73, "poses1-2": 1.29, "poses1-3": 1.12, "poses1-4": 1.15,
               "poses1-5": 1.03},
    "Stable Linear": {"poses1": 0.78, "poses1-2": 0.80, "poses1-3": 0.79, "poses1-4": 0.81,
                      "poses1-5": 0.75},
}

# Seed report, section 5.2 (text; its Fig. 6 is a picture): RNNs on all 5 poses at 500 ms.
REPORT_RNN_MAE_500MS_DEG = 15.0
