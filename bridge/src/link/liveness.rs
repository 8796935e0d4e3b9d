//! The liveness mirror: a Zenoh liveliness token for each process of this host whose
//! iceoryx2 node is alive, and an iceoryx2 node of the name of each process of the other host
//! whose token is alive (the watchdogs of the plant, the controller and the planner look
//! their peers up by name).

use super::{spawn, Link, LinkError};
use crate::{direction, Direction, Role, Service};
use runtime::ipc;
use std::collections::btree_map::Entry;
use std::collections::BTreeMap;
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::sample::SampleKind;
use zenoh::Wait;

impl Link {
    /// Starts the thread that mirrors the liveness of the processes of this host (`here`)
    /// and of the other one (`there`), until [`Link::stop`].
    pub fn mirror_liveness(
        &self,
        here: &[Role],
        there: &[Role],
    ) -> Result<JoinHandle<()>, LinkError> {
        let link = self.clone();
        let (here, there) = (here.to_vec(), there.to_vec());
        spawn("liveness".into(), "the liveness thread", move || {
            mirror(&link, &here, &there)
        })
    }
}

/// The Zenoh key of the liveliness token of `role` in run `run`.
fn alive_key(run: &str, role: Role) -> String {
    format!("quadsim/{run}/alive/{}", role.node_name())
}

/// The process whose token `key` is, if it names one.
fn role_of_key(key: &str) -> Option<Role> {
    key.rsplit('/').next().and_then(Role::of_name)
}

fn mirror(link: &Link, here: &[Role], there: &[Role]) {
    // A registry scan takes hundreds of microseconds: never at the forwarding threads' priority.
    runtime::realtime::demote_current_thread(None);
    let s = &*link.settings;
    let key = format!("quadsim/{}/alive/*", s.run);
    let Ok(sub) = link
        .session
        .liveliness()
        .declare_subscriber(&key)
        .history(true)
        .wait()
    else {
        eprintln!("quadsim-bridge: warning: no liveliness subscriber on {key}; peers' liveness not mirrored");
        return;
    };
    let mut tokens: BTreeMap<Role, zenoh::liveliness::LivelinessToken> = BTreeMap::new();
    let mut mirrors: BTreeMap<Role, iceoryx2::node::Node<ipc::Svc>> = BTreeMap::new();
    let mut announced = Vec::new();
    let references_in = direction(Service::Reference, here, there) == Direction::Import;
    while !link.flags.stopping() {
        while let Ok(Some(sample)) = sub.try_recv() {
            let Some(role) = role_of_key(sample.key_expr().as_str()) else {
                continue;
            };
            if here.contains(&role) {
                continue;
            }
            match sample.kind() {
                SampleKind::Put => {
                    let Entry::Vacant(v) = mirrors.entry(role) else {
                        continue;
                    };
                    match ipc::node(&s.cfg, role.node_name()) {
                        Ok(n) => {
                            v.insert(n);
                            if !announced.contains(&role) {
                                announced.push(role);
                                let line = format!("{} ready", role.node_name());
                                if let Err(e) = ipc::signal_ready(s.announce.as_deref(), &line) {
                                    eprintln!("quadsim-bridge: warning: announcing {line}: {e}");
                                }
                            }
                        }
                        Err(e) => eprintln!(
                            "quadsim-bridge: warning: mirroring {}: {e}",
                            role.node_name()
                        ),
                    }
                }
                SampleKind::Delete => {
                    mirrors.remove(&role);
                }
            }
        }
        if let Ok((alive, _)) = ipc::live_nodes(&s.cfg) {
            for &role in here {
                // A controller is announced once its references flow (it is ready then).
                let started =
                    role != Role::Controller || !references_in || link.flags.reference_came();
                let up = started && alive.iter().any(|n| n == role.node_name());
                if up && !tokens.contains_key(&role) {
                    let k = alive_key(&s.run, role);
                    if let Ok(t) = link.session.liveliness().declare_token(&k).wait() {
                        tokens.insert(role, t);
                    }
                } else if !up {
                    tokens.remove(&role);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_names_its_process_last() {
        let k = alive_key("run-7", Role::Planner);
        assert_eq!(k, "quadsim/run-7/alive/planner");
        assert_eq!(role_of_key(&k), Some(Role::Planner));
        assert_eq!(role_of_key("quadsim/run-7/alive/pilot"), None);
        assert_eq!(role_of_key(""), None);
    }
}
