//! The hello handshake: each bridge answers queries for its hello on
//! `quadsim/<run>/hello/<side>` and asks for its peer's, before anything is forwarded.

use super::{Link, LinkError};
use crate::{Hello, Side};
use runtime::clock::monotonic_ns;
use runtime::ipc;
use std::time::Duration;
use zenoh::Wait;

/// The Zenoh key of the hello of the bridge of `side` in run `run`.
pub fn hello_key(run: &str, side: Side) -> String {
    format!("quadsim/{run}/hello/{side}")
}

impl Link {
    /// Answers every query for this bridge's hello (`side`'s) for as long as the result
    /// lives.
    pub fn offer_hello(
        &self,
        side: Side,
        hello: &Hello,
    ) -> Result<zenoh::query::Queryable<()>, LinkError> {
        let text = serde_json::to_string(hello).map_err(LinkError::Hello)?;
        let key = hello_key(&self.settings.run, side);
        self.session
            .declare_queryable(&key)
            .callback(move |query| {
                let key = query.key_expr().clone();
                let _ = query.reply(key, text.clone()).wait();
            })
            .wait()
            .map_err(|e| LinkError::Declare {
                key: key.clone(),
                reason: e.to_string(),
            })
    }

    /// The handshake: offers this bridge's hello (`ours`, of `side`), waits up to
    /// `timeout_s` for the peer's and checks it. The peer's hello and the answerer of ours
    /// (to keep for the run); None when a termination was requested. `endpoints` are named
    /// when no peer answers.
    pub fn handshake(
        &self,
        side: Side,
        ours: &Hello,
        timeout_s: f64,
        endpoints: &[String],
    ) -> Result<Option<(zenoh::query::Queryable<()>, Hello)>, LinkError> {
        let answerer = self.offer_hello(side, ours)?;
        let Some(peer) = self.wait_for_hello(side.peer(), timeout_s)? else {
            if ipc::termination_requested() {
                return Ok(None);
            }
            return Err(LinkError::NoPeer {
                peer: side.peer(),
                run: self.settings.run.clone(),
                timeout_s,
                endpoints: endpoints.join(", "),
            });
        };
        if let Err(e) = ours.check(&peer) {
            // The peer may not have our hello yet: it should refuse us too, naming both values.
            std::thread::sleep(Duration::from_secs(1));
            return Err(LinkError::Refused(e));
        }
        Ok(Some((answerer, peer)))
    }

    /// Asks for the hello of the peer bridge (`peer`'s side) every 100 ms until it answers
    /// (None: `timeout_s` passed, or a termination was requested).
    pub fn wait_for_hello(&self, peer: Side, timeout_s: f64) -> Result<Option<Hello>, LinkError> {
        let key = hello_key(&self.settings.run, peer);
        let end = monotonic_ns() + (timeout_s * 1e9) as u64;
        while monotonic_ns() < end && !ipc::termination_requested() {
            let replies = self
                .session
                .get(&key)
                .timeout(Duration::from_millis(100))
                .wait()
                .map_err(|e| LinkError::Ask {
                    key: key.clone(),
                    reason: e.to_string(),
                })?;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    return parse_hello(&key, &sample.payload().to_bytes()).map(Some);
                }
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        Ok(None)
    }
}

/// The peer's hello from the bytes of its answer on `key`.
fn parse_hello(key: &str, bytes: &[u8]) -> Result<Hello, LinkError> {
    serde_json::from_slice(bytes).map_err(|source| LinkError::NotHello {
        key: key.to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parse_here;

    #[test]
    fn each_side_answers_on_its_own_key_and_asks_on_the_other() {
        let here = parse_here("plant,planner").unwrap();
        let side = Side::of(&here);
        assert_eq!(hello_key("run-7", side), "quadsim/run-7/hello/plant-host");
        assert_eq!(
            hello_key("run-7", side.peer()),
            "quadsim/run-7/hello/remote-host"
        );
    }

    #[test]
    fn a_hello_round_trips_and_anything_else_is_refused_naming_the_key() {
        let here = parse_here("controller").unwrap();
        let hello = Hello::new(2, true, &here);
        let text = serde_json::to_string(&hello).unwrap();
        assert_eq!(parse_hello("k", text.as_bytes()).unwrap(), hello);
        let e = parse_hello("quadsim/r/hello/remote-host", b"{\"x\": 1}").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("the peer's hello on quadsim/r/hello/remote-host is not"),
            "{e}"
        );
        assert!(std::error::Error::source(&e).is_some());
    }
}
