//! One CAN bus abstraction with three backends: the virtual bus (a socketcand-protocol hub on
//! 127.0.0.1), SLCAN serial adapters and Linux SocketCAN.

use crate::frame::CanFrame;
use anyhow::{bail, Context, Result};
use std::future::Future;

pub mod slcan;
pub mod socketcan;
pub mod socketcand;
pub mod vbus;

/// A frame as received, with the host's receive time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Received {
    /// Receive time, nanoseconds since the Unix epoch (host clock, or an adapter clock anchored to it).
    pub t_ns: i64,
    /// The frame.
    pub frame: CanFrame,
}

/// A CAN bus the host can send to and receive from.
pub trait CanBus: Send {
    /// Whether this bus can carry `frame` (a classic-only bus cannot carry FD frames, say);
    /// the error says why not. [`send`](Self::send) fails on such a frame.
    fn check(&self, frame: &CanFrame) -> Result<()>;
    /// Sends one frame.
    fn send(&mut self, frame: &CanFrame) -> impl Future<Output = Result<()>> + Send;
    /// Waits for the next frame from another node.
    fn recv(&mut self) -> impl Future<Output = Result<Received>> + Send;
}

/// Wall-clock time in nanoseconds since the Unix epoch.
pub fn now_ns() -> i64 {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    d.as_nanos() as i64
}

/// Where a bus is, as given on the command line.
///
/// `vbus://127.0.0.1:29536/can0` (or `vbus:can0` for the default hub), `slcan:/dev/ttyUSB0` with
/// optional `?bitrate=250000&baud=115200`, `socketcan:can0`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BusSpec {
    /// The virtual bus hub.
    Vbus {
        /// Hub address, host:port.
        addr: String,
        /// Bus (channel) name on the hub.
        channel: String,
    },
    /// SLCAN adapter on a serial port.
    Slcan {
        /// Serial device path.
        path: String,
        /// CAN bit rate.
        bitrate: u32,
        /// Serial baud rate.
        baud: u32,
    },
    /// Linux SocketCAN interface.
    SocketCan {
        /// Interface name.
        iface: String,
    },
}

/// Default address of the virtual bus hub.
pub const DEFAULT_VBUS_ADDR: &str = "127.0.0.1:29536";

impl std::str::FromStr for BusSpec {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        let (scheme, rest) = s
            .split_once(':')
            .with_context(|| format!("bus `{s}`: expected vbus:…, slcan:… or socketcan:…"))?;
        let (main, query) = rest.split_once('?').unwrap_or((rest, ""));
        let mut params = std::collections::BTreeMap::new();
        for kv in query.split('&').filter(|p| !p.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .with_context(|| format!("bus `{s}`: bad option `{kv}`"))?;
            params.insert(k, v);
        }
        let num = |k: &str, default: u32| -> Result<u32> {
            match params.get(k) {
                Some(v) => v
                    .parse()
                    .with_context(|| format!("bus `{s}`: option {k}=`{v}` is not a number")),
                None => Ok(default),
            }
        };
        match scheme {
            "vbus" => {
                let main = main.trim_start_matches("//");
                let (addr, channel) = match main.rsplit_once('/') {
                    Some((a, c)) => (a.to_string(), c.to_string()),
                    None => (DEFAULT_VBUS_ADDR.to_string(), main.to_string()),
                };
                if channel.is_empty() {
                    bail!("bus `{s}`: no channel name");
                }
                Ok(BusSpec::Vbus { addr, channel })
            }
            "slcan" => Ok(BusSpec::Slcan {
                path: main.trim_start_matches("//").to_string(),
                bitrate: num("bitrate", 250_000)?,
                baud: num("baud", 115_200)?,
            }),
            "socketcan" => Ok(BusSpec::SocketCan {
                iface: main.trim_start_matches("//").to_string(),
            }),
            other => bail!("bus `{s}`: unknown scheme `{other}` (vbus, slcan, socketcan)"),
        }
    }
}

/// Any of the three backends, chosen at run time.
pub enum AnyBus {
    /// Virtual bus client.
    Vbus(vbus::VbusClient),
    /// SLCAN adapter.
    Slcan(slcan::SlcanBus),
    /// SocketCAN interface.
    SocketCan(socketcan::SocketCanBus),
}

impl AnyBus {
    /// Opens the bus named by `spec`.
    pub async fn open(spec: &BusSpec) -> Result<AnyBus> {
        Ok(match spec {
            BusSpec::Vbus { addr, channel } => AnyBus::Vbus(vbus::VbusClient::connect(addr, channel).await?),
            BusSpec::Slcan { path, bitrate, baud } => {
                AnyBus::Slcan(slcan::SlcanBus::open(path, *bitrate, *baud).await?)
            }
            BusSpec::SocketCan { iface } => AnyBus::SocketCan(socketcan::SocketCanBus::open(iface)?),
        })
    }
}

impl CanBus for AnyBus {
    fn check(&self, frame: &CanFrame) -> Result<()> {
        match self {
            AnyBus::Vbus(b) => b.check(frame),
            AnyBus::Slcan(b) => b.check(frame),
            AnyBus::SocketCan(b) => b.check(frame),
        }
    }
    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        match self {
            AnyBus::Vbus(b) => b.send(frame).await,
            AnyBus::Slcan(b) => b.send(frame).await,
            AnyBus::SocketCan(b) => b.send(frame).await,
        }
    }
    async fn recv(&mut self) -> Result<Received> {
        match self {
            AnyBus::Vbus(b) => b.recv().await,
            AnyBus::Slcan(b) => b.recv().await,
            AnyBus::SocketCan(b) => b.recv().await,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_specs_parse() {
        assert_eq!(
            "vbus:can0".parse::<BusSpec>().unwrap(),
            BusSpec::Vbus {
                addr: DEFAULT_VBUS_ADDR.into(),
                channel: "can0".into()
            }
        );
        assert_eq!(
            "vbus://127.0.0.1:4000/field".parse::<BusSpec>().unwrap(),
            BusSpec::Vbus {
                addr: "127.0.0.1:4000".into(),
                channel: "field".into()
            }
        );
        assert_eq!(
            "slcan:/dev/ttyACM0?bitrate=500000".parse::<BusSpec>().unwrap(),
            BusSpec::Slcan {
                path: "/dev/ttyACM0".into(),
                bitrate: 500_000,
                baud: 115_200
            }
        );
        assert!("slcan:/dev/x?bitrate=fast".parse::<BusSpec>().is_err());
        assert!("can0".parse::<BusSpec>().is_err());
    }
}
