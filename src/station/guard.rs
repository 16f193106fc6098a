//! The landing guard: from take-off on, every way out of a flight lands the swarm. A flight
//! that returns an error or panics while drones may be in the air has them landed before the
//! links close (the firmware's watchdog would otherwise cut their motors in the air 2 s
//! later), and the failure is still reported.

use std::any::Any;
use std::future::Future;
use std::panic::AssertUnwindSafe;
use std::sync::Mutex;

use futures::FutureExt;

/// Which drones may be in the air: the flight marks each one when its take-off goes out and
/// unmarks it when its one land (or the emergency stop) does, so that a guard lands only
/// those (a land sent to a drone on the floor would plan a landing from there, motors
/// turning).
#[derive(Debug, Default)]
pub struct Airborne(Mutex<Vec<bool>>);

impl Airborne {
    /// None of `n` drones is up.
    pub fn new(n: usize) -> Airborne {
        Airborne(Mutex::new(vec![false; n]))
    }

    fn with<R>(&self, f: impl FnOnce(&mut Vec<bool>) -> R) -> R {
        // A panic elsewhere must not hide who is up: take the list even if poisoned.
        let mut up = self.0.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut up)
    }

    /// Drone `k`'s take-off went out.
    pub fn took_off(&self, k: usize) {
        self.with(|up| up.get_mut(k).map(|u| *u = true));
    }

    /// Drone `k`'s land went out (or it was stopped).
    pub fn landed(&self, k: usize) {
        self.with(|up| up.get_mut(k).map(|u| *u = false));
    }

    /// Every drone is down (or stopped).
    pub fn clear(&self) {
        self.with(|up| up.iter_mut().for_each(|u| *u = false));
    }

    /// The drones that may be in the air.
    pub fn up(&self) -> Vec<usize> {
        self.with(|up| (0..up.len()).filter(|&k| up[k]).collect())
    }
}

/// How a guarded flight went wrong.
#[derive(Debug)]
pub enum Failure<E> {
    /// It returned this error.
    Error(E),
    /// It panicked with this message.
    Panic(String),
}

/// Runs `flight`; if it fails (an error or a panic) while drones are up in `airborne`,
/// awaits `land` of those drones before returning the failure with them. `land` is not run
/// after a success or a failure with every drone down.
pub async fn guarded<T, E, L>(
    airborne: &Airborne,
    flight: impl Future<Output = Result<T, E>>,
    land: impl FnOnce(Vec<usize>) -> L,
) -> Result<T, (Failure<E>, Vec<usize>)>
where
    L: Future<Output = ()>,
{
    let failure = match AssertUnwindSafe(flight).catch_unwind().await {
        Ok(Ok(v)) => return Ok(v),
        Ok(Err(e)) => Failure::Error(e),
        Err(panic) => Failure::Panic(panic_message(panic.as_ref())),
    };
    let up = airborne.up();
    if !up.is_empty() {
        land(up.clone()).await;
        airborne.clear();
    }
    Err((failure, up))
}

fn panic_message(p: &(dyn Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    /// A flight of three drones: `take_off` of them take off, drone 0 lands on its own,
    /// then it ends with `end` (landing the others first when it ends well). Returns its result and the drones the guard landed.
    async fn run(
        take_off: usize,
        end: fn() -> Result<u8, &'static str>,
    ) -> (Result<u8, Failure<&'static str>>, Vec<usize>) {
        let airborne = Airborne::new(3);
        let landed = Cell::new(Vec::new());
        let flight = async {
            for k in 0..take_off {
                airborne.took_off(k);
            }
            airborne.landed(0);
            tokio::task::yield_now().await;
            let out = end();
            if out.is_ok() {
                // A flight that ends well has landed everyone.
                airborne.clear();
            }
            out
        };
        let out = guarded(&airborne, flight, |up| async { landed.set(up) }).await;
        assert!(airborne.up().is_empty());
        let landed = landed.take();
        let out = out.map_err(|(f, up)| {
            assert_eq!(up, landed, "the failure names those landed");
            f
        });
        (out, landed)
    }

    #[tokio::test]
    async fn a_failure_in_the_air_lands_those_up_first() {
        let (out, landed) = run(3, || Err("link")).await;
        assert!(matches!(out, Err(Failure::Error("link"))));
        assert_eq!(landed, [1, 2], "drone 0 landed already");
        // A partial take-off: only the one that went up.
        let (out, landed) = run(2, || panic!("law bug")).await;
        assert!(
            matches!(&out, Err(Failure::Panic(m)) if m == "law bug"),
            "{out:?}"
        );
        assert_eq!(landed, [1]);
    }

    #[tokio::test]
    async fn success_or_a_failure_on_the_ground_lands_nothing() {
        let (out, landed) = run(3, || Ok(7)).await;
        assert!(matches!(out, Ok(7)) && landed.is_empty());
        let (out, landed) = run(0, || Err("param")).await;
        assert!(matches!(out, Err(Failure::Error("param"))) && landed.is_empty());
        let (out, landed) = run(0, || panic!("before take-off")).await;
        assert!(matches!(out, Err(Failure::Panic(_))) && landed.is_empty());
    }
}
