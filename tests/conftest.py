import pytest
import warp as wp

wp.config.quiet = True
wp.config.log_level = wp.LOG_WARNING  # warp 1.19's switch: no module-load lines in test output

# `make test` runs the suite on two pytest-xdist workers with `--dist loadgroup`: the tests of one group run
# on one worker, in file order. Ray: one Ray instance at a time on this machine. The rest: modules whose
# tests share a module-scoped server, clone or app (set up once, not once per worker) or its state.
MODULE_GROUPS = {
    "test_ray.py": "ray", "test_ray_node.py": "ray", "test_ray_ports.py": "ray",
    "test_readme.py": "readme", "test_server_exports.py": "server_exports", "test_server_pages.py": "server_pages",
    "test_viewer.py": "viewer", "test_server_experiment_plots.py": "experiment_plots",
}


def pytest_collection_modifyitems(config, items):
    # schemathesis 4 gives every operation's test the same node id (test_no_server_error); xdist sends tests by id, so
    # all but the first would be lost: each gets its own name, which carries the operation ([POST /jobs])
    seen = {}
    for item in items:
        seen[item.nodeid] = seen.get(item.nodeid, 0) + 1
    for item in items:
        if seen[item.nodeid] > 1 and item.name != item.nodeid.rsplit("::", 1)[-1]:
            unique = f"{item.parent.nodeid}::{item.name}"
            if hasattr(item, "_id"):  # pytest ≥ 9 keeps the id structured
                from _pytest.nodeid import NodeId

                item._id = NodeId.parse(unique)
            else:
                item._nodeid = unique
    grouped, slow, rest = [], [], []
    for item in items:
        group = MODULE_GROUPS.get(item.path.name)
        if group is None and item.get_closest_marker("browser"):
            group = "browser"  # one Chromium at a time: two beside each other on 2 cores make the page timings flaky
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
            grouped.append(item)
        elif item.get_closest_marker("slow"):
            slow.append(item)
        else:
            rest.append(item)
    # the longest ungrouped tests first, so that no worker starts a 100 s test when the other is nearly done
    # (xdist hands out the groups, largest first, then single tests in this order)
    items[:] = grouped + slow + rest
