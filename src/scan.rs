//! `cfbridge scan`: the Crazyradio dongles on this machine and the Crazyflies that answer on
//! the given channels and addresses. With no dongle it says so at once.

use std::time::Duration;

use crazyflie_lib::crazyflie_link::LinkContext;

/// What a scan found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ScanResult {
    /// Serial numbers of the dongles found.
    pub radios: Vec<String>,
    /// URIs of the Crazyflies that answered.
    pub crazyflies: Vec<String>,
}

/// Why a scan could not run.
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    /// No dongle (or no USB at all).
    #[error("no Crazyradio found: {0}")]
    NoRadio(String),
    /// The radio layer failed.
    #[error("scan failed: {0}")]
    Radio(String),
}

/// Lists the dongles, then asks every address of `addresses` on the radio's channels.
pub async fn scan(addresses: &[[u8; 5]]) -> Result<ScanResult, ScanError> {
    if cfg!(target_os = "linux") && !std::path::Path::new("/dev/bus/usb").exists() {
        return Err(ScanError::NoRadio(
            "this machine has no USB bus (/dev/bus/usb is missing)".into(),
        ));
    }
    // libusb can panic while setting up; keep that in its own thread.
    let radios = tokio::task::spawn_blocking(
        crazyflie_lib::crazyflie_link::crazyradio::Crazyradio::list_serials,
    )
    .await
    .map_err(|e| ScanError::NoRadio(format!("the USB stack failed: {e}")))?
    .map_err(|e| ScanError::Radio(e.to_string()))?;
    if radios.is_empty() {
        return Err(ScanError::NoRadio("no dongle is plugged in".into()));
    }
    let ctx = LinkContext::new();
    let mut crazyflies = Vec::new();
    for a in addresses {
        let found = tokio::time::timeout(Duration::from_secs(10), ctx.scan(*a))
            .await
            .map_err(|_| ScanError::Radio("the radio did not answer within 10 s".into()))?
            .map_err(|e| ScanError::Radio(e.to_string()))?;
        crazyflies.extend(found);
    }
    Ok(ScanResult { radios, crazyflies })
}

#[cfg(test)]
mod tests {
    #[tokio::test]
    async fn without_usb_it_says_so() {
        if std::path::Path::new("/dev/bus/usb").exists() {
            return; // a machine with USB: nothing to show here
        }
        let e = super::scan(&[[0xE7; 5]]).await.unwrap_err();
        assert!(e.to_string().contains("no Crazyradio"), "{e}");
    }
}
