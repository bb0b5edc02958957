//! Networks for the loop's boards on separate hosts (issue 26): on one machine, two network namespaces
//! joined by a veth pair stand for two hosts ([`netns`]); a worker on another host served by `deltaloop
//! worker --listen` ([`listen`]) and reached through a local proxy process ([`proxy`]) over the TCP
//! control channel ([`control_channel`]); the address of this host that faces another ([`route`]).

pub mod control_channel;
pub mod listen;
pub mod netns;
pub mod proxy;
pub mod route;
