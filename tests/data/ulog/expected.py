#!/usr/bin/env python3
"""Write expected.json: what pyulog reads from each sample log in this folder.

The quadtune-ulog tests compare the Rust reader against this file. It is run
by hand, once, when the sample logs or the choice of checked values change;
CI does not run it (CI has no pyulog). See SOURCE.md for the pyulog version
the committed expected.json came from.

    python3 -m venv /tmp/pyulog-venv && /tmp/pyulog-venv/bin/pip install pyulog
    /tmp/pyulog-venv/bin/python tests/data/ulog/expected.py
"""

import importlib.metadata
import json
import math
import os

import pyulog

HERE = os.path.dirname(os.path.abspath(__file__))

LOGS = [
    "sample.ulg",
    "sample_appended_multiple.ulg",
    "sample_log_small.ulg",
    "sample_logging_tagged_and_default_params.ulg",
    "sample_px4_events.ulg",
]

# (topic, multi_id, field) in order of preference; the first three topics
# found in a log are checked, each on "timestamp" and the named field.
CANDIDATE_FIELDS = [
    ("sensor_combined", 0, "gyro_rad[0]"),
    ("sensor_combined", 0, "gyro_rad_s[0]"),
    ("vehicle_attitude", 0, "q[0]"),
    ("actuator_outputs", 1, "output[0]"),
    ("vehicle_local_position", 0, "z"),
    ("actuator_outputs", 0, "output[0]"),
    ("battery_status", 0, "voltage_v"),
]

# Parameters whose initial values are checked, in order of preference; the
# list is filled up to three from the sorted parameter names.
CANDIDATE_PARAMS = ["MC_ROLLRATE_P", "SYS_AUTOSTART", "MPC_XY_VEL_MAX", "MC_PITCHRATE_P"]


def plain(value):
    """A numpy scalar (or a Python one) as a JSON-ready Python value.

    float32 becomes the Python float of the same value (exact, as numpy's
    float32 -> float conversion is), integers stay integers.
    """
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError("non-finite value %r cannot be written to JSON" % value)
    return value


def sample_values(dataset, field):
    column = dataset.data[field]
    n = len(column)
    indices = [0, n // 2, n - 1]
    return {"indices": indices, "values": [plain(column[i]) for i in indices]}


def describe(path):
    ulog = pyulog.ULog(path)
    out = {}
    out["file_corruption"] = bool(ulog.file_corruption)
    out["has_data_appended"] = bool(ulog.has_data_appended)
    out["start_timestamp"] = ulog.start_timestamp
    # pyulog lists only subscriptions that received data.
    out["topics"] = sorted(
        [d.name, d.multi_id, len(d.data["timestamp"])] for d in ulog.data_list
    )
    params = ulog.initial_parameters
    out["initial_param_count"] = len(params)
    chosen = [p for p in CANDIDATE_PARAMS if p in params][:3]
    for name in sorted(params):
        if len(chosen) >= 3:
            break
        if name not in chosen:
            chosen.append(name)
    out["params"] = {name: plain(params[name]) for name in chosen}
    out["info"] = {
        key: ulog.msg_info_dict[key]
        for key in ("sys_name", "ver_hw")
        if key in ulog.msg_info_dict
    }
    out["multi_info_sets"] = {
        key: len(sets) for key, sets in sorted(ulog.msg_info_multiple_dict.items())
    }
    out["dropouts"] = [[d.timestamp, d.duration] for d in ulog.dropouts]
    out["logged_message_count"] = len(ulog.logged_messages)
    out["tagged_message_count"] = sum(
        len(v) for v in ulog.logged_messages_tagged.values()
    )
    out["first_logged_message"] = (
        [ulog.logged_messages[0].timestamp, ulog.logged_messages[0].log_level,
         ulog.logged_messages[0].message]
        if ulog.logged_messages else None
    )
    out["changed_params"] = [
        [t, name, plain(value)] for (t, name, value) in ulog.changed_parameters
    ]
    out["default_param_counts"] = {
        str(bit): len(ulog.get_default_parameters(bit)) for bit in (0, 1)
    }

    samples = []
    seen = set()
    for topic, multi_id, field in CANDIDATE_FIELDS:
        if len(samples) >= 3 or (topic, multi_id) in seen:
            continue
        try:
            dataset = ulog.get_dataset(topic, multi_id)
        except (KeyError, IndexError, ValueError):
            continue
        if field not in dataset.data:
            continue
        seen.add((topic, multi_id))
        samples.append({
            "topic": topic,
            "multi_id": multi_id,
            "fields": {
                "timestamp": sample_values(dataset, "timestamp"),
                field: sample_values(dataset, field),
            },
        })
    out["samples"] = samples
    return out


def main():
    expected = {
        "pyulog_version": importlib.metadata.version("pyulog"),
        "logs": {name: describe(os.path.join(HERE, name)) for name in LOGS},
    }
    with open(os.path.join(HERE, "expected.json"), "w", encoding="utf-8") as handle:
        json.dump(expected, handle, indent=1, sort_keys=True, allow_nan=False)
        handle.write("\n")


if __name__ == "__main__":
    main()
