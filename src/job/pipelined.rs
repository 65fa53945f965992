//! One producer thread, a pool of workers each with its own state (an ONNX session, say), and the
//! results handed to the caller in the order they were produced. The queues are bounded, so memory
//! stays flat on long footage; when the caller stops (cancelled, failed) the workers stop, the
//! queue closes and the producer stops too.

use std::collections::BTreeMap;
use std::sync::mpsc::sync_channel;
use std::sync::{Arc, Mutex};

/// Runs `produce` (it hands items to `send`, which says `false` once nobody listens) on one
/// thread, `work` on one thread per state, and `consume` on the calling thread, in production order.
pub fn pipelined<S, W, R, E>(
    states: &mut [S],
    produce: impl FnOnce(&mut dyn FnMut(W) -> bool) -> Result<(), E> + Send,
    work: impl Fn(&mut S, W) -> Result<R, E> + Sync,
    mut consume: impl FnMut(R) -> Result<(), E>,
) -> Result<(), E>
where
    S: Send,
    W: Send,
    R: Send,
    E: Send,
{
    let n = states.len().max(1);
    let (work_tx, work_rx) = sync_channel::<(usize, W)>(2 * n);
    // shared by the workers; when the last one stops, the queue closes and the producer stops
    let work_rx = Arc::new(Mutex::new(work_rx));
    let (res_tx, res_rx) = sync_channel::<(usize, Result<R, E>)>(4 * n);
    std::thread::scope(|s| {
        let producer = s.spawn(move || {
            let mut seq = 0;
            let mut send = |w: W| {
                let sent = work_tx.send((seq, w)).is_ok();
                seq += 1;
                sent
            };
            produce(&mut send)
        });
        let work = &work;
        for state in states.iter_mut() {
            let (rx, tx) = (work_rx.clone(), res_tx.clone());
            s.spawn(move || loop {
                let Ok((seq, w)) = rx.lock().expect("queue lock").recv() else { break };
                if tx.send((seq, work(state, w))).is_err() {
                    break;
                }
            });
        }
        drop(res_tx);
        drop(work_rx);
        // whatever order the workers finish in
        let mut pending = BTreeMap::new();
        let mut next = 0usize;
        let mut outcome = Ok(());
        'results: for (seq, r) in res_rx.iter() {
            pending.insert(seq, r);
            while let Some(r) = pending.remove(&next) {
                next += 1;
                if let Err(e) = r.and_then(&mut consume) {
                    outcome = Err(e);
                    break 'results;
                }
            }
        }
        // stop the producer (it sees the closed queue) before reporting
        drop(res_rx);
        let produced = producer.join().expect("producer thread");
        outcome?;
        produced
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_in_production_order_and_a_stop_stops_the_producer() {
        // workers finish out of order (later items are faster), the consumer still sees 0, 1, 2 …
        let mut states = vec![0usize; 3];
        let mut seen = Vec::new();
        let r: Result<(), String> = pipelined(
            &mut states,
            |send| {
                for i in 0..50 {
                    if !send(i) {
                        break;
                    }
                }
                Ok(())
            },
            |count, i: usize| {
                *count += 1;
                std::thread::sleep(std::time::Duration::from_micros(((50 - i) * 20) as u64));
                Ok(i * 10)
            },
            |v| {
                seen.push(v);
                Ok(())
            },
        );
        assert!(r.is_ok());
        assert_eq!(seen, (0..50).map(|i| i * 10).collect::<Vec<_>>());
        assert_eq!(states.iter().sum::<usize>(), 50);

        // a consumer error ends the run without the producer blocking forever on a full queue
        let produced = std::sync::atomic::AtomicUsize::new(0);
        let r: Result<(), String> = pipelined(
            &mut [(), ()],
            |send| {
                for i in 0..1_000_000 {
                    produced.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if !send(i) {
                        break;
                    }
                }
                Ok(())
            },
            |_, i: usize| Ok(i),
            |v| if v == 3 { Err("stop".to_string()) } else { Ok(()) },
        );
        assert_eq!(r, Err("stop".to_string()));
        assert!(produced.into_inner() < 1_000_000);
    }
}
