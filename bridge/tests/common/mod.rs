//! Shared by the DDS tests and the DDS benchmark (`#[path]` from benches/).

/// DDS must never leave the machine: refuse to run outside a private network namespace
/// (`unshare -n` with only loopback up; tests/run.sh and tests/ros/bench.sh start them so).
pub fn require_private_netns() {
    // /proc/net/dev lists the interfaces of this process's network namespace.
    let interfaces: Vec<String> = std::fs::read_to_string("/proc/net/dev")
        .expect("/proc/net/dev is readable")
        .lines()
        .skip(2)
        .filter_map(|l| l.split(':').next().map(|n| n.trim().to_string()))
        .collect();
    assert_eq!(
        interfaces,
        ["lo"],
        "DDS runs only inside `unshare -n` (found interfaces {interfaces:?}); use tests/run.sh or tests/ros/bench.sh"
    );
}
