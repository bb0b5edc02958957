//! Networks for the loop's boards on separate hosts (issue 26): on one machine, two network namespaces
//! joined by a veth pair stand for two hosts ([`netns`]). A leaf: it uses nothing else of the crate.

pub mod netns;
