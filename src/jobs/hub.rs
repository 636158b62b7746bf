//! Live fan-out of recorded events to subscribers in this process. The store is the truth: a subscriber
//! first reads what is recorded, then follows the live channel, and falls back to the store whenever it
//! lags, the channel closes, or nothing arrives for a while. Events another replica recorded arrive as
//! [`Live::Recorded`] (from the store's notifications): the subscriber then reads them from the store.

use std::collections::HashMap;
use std::sync::Mutex;

use tokio::sync::broadcast;

use crate::store::model::StoredEvent;

const CHANNEL_CAPACITY: usize = 1024;

/// What a subscriber of a job hears.
#[derive(Debug, Clone)]
pub enum Live {
    /// An event this process recorded.
    Event(StoredEvent),
    /// Events up to this sequence number were recorded, possibly by another replica.
    Recorded(u64),
}

#[derive(Default)]
pub struct Hub {
    channels: Mutex<HashMap<String, broadcast::Sender<Live>>>,
}

impl Hub {
    pub fn subscribe(&self, job_id: &str) -> broadcast::Receiver<Live> {
        let mut map = self.channels.lock().expect("hub lock");
        map.entry(job_id.to_string())
            .or_insert_with(|| broadcast::channel(CHANNEL_CAPACITY).0)
            .subscribe()
    }

    /// Hand an event that is already in the store to the live subscribers. A terminal event closes the
    /// job's channel once delivered.
    pub fn publish(&self, ev: &StoredEvent) {
        let mut map = self.channels.lock().expect("hub lock");
        if let Some(tx) = map.get(&ev.job_id) {
            let _ = tx.send(Live::Event(ev.clone()));
        }
        if ev.is_terminal() {
            map.remove(&ev.job_id);
        }
    }

    /// Tell a job's subscribers, if it has any here, that events up to `seq` were recorded.
    pub fn notify(&self, job_id: &str, seq: u64) {
        if let Some(tx) = self.channels.lock().expect("hub lock").get(job_id) {
            let _ = tx.send(Live::Recorded(seq));
        }
    }

    /// Forget a job's channel when its last subscriber has gone.
    pub fn release(&self, job_id: &str) {
        let mut map = self.channels.lock().expect("hub lock");
        if map.get(job_id).is_some_and(|tx| tx.receiver_count() == 0) {
            map.remove(job_id);
        }
    }

    /// Close every channel (shutdown): subscribers see the end of their live stream.
    pub fn close_all(&self) {
        self.channels.lock().expect("hub lock").clear();
    }
}
