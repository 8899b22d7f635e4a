//! The virtual CAN bus: a hub on 127.0.0.1 that speaks the socketcand protocol in raw mode, so
//! separate processes (the simulated unit, the logger, the replayer, python-can's `socketcand`
//! interface) share one bus without kernel CAN.
//!
//! Every frame a client sends is stamped with the hub's clock (the bus time) and delivered to every
//! other client on the same channel, like SocketCAN without `recv_own_msgs`. A client that does not
//! read fast enough gets frames dropped at the hub (as a kernel socket buffer overrun would), and the
//! hub counts them; it never blocks the bus for one slow reader.

use super::socketcand::{self, Msg, Splitter};
use super::{now_ns, CanBus, Received};
use crate::frame::CanFrame;
use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;

/// Frames a client may have queued at the hub before the hub drops for it.
pub const CLIENT_QUEUE: usize = 1 << 16;

type Peer = (u64, mpsc::Sender<(i64, CanFrame)>);

/// Counters of a running hub.
#[derive(Debug, Default)]
pub struct HubStats {
    /// Frames received from clients.
    pub frames_in: AtomicU64,
    /// Frame deliveries to clients.
    pub frames_out: AtomicU64,
    /// Deliveries dropped because a client's queue was full.
    pub dropped: AtomicU64,
    /// Clients that connected.
    pub clients: AtomicU64,
}

#[derive(Default)]
struct Channels {
    next_id: u64,
    peers: HashMap<String, Vec<Peer>>,
}

/// A running hub.
pub struct Hub {
    listener: TcpListener,
    channels: Arc<Mutex<Channels>>,
    stats: Arc<HubStats>,
}

impl Hub {
    /// Binds the hub; `addr` should be a loopback address (`127.0.0.1:0` picks a free port).
    pub async fn bind(addr: &str) -> Result<Hub> {
        let listener = TcpListener::bind(addr)
            .await
            .with_context(|| format!("vbus: cannot bind {addr}"))?;
        Ok(Hub {
            listener,
            channels: Arc::default(),
            stats: Arc::default(),
        })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> Result<std::net::SocketAddr> {
        Ok(self.listener.local_addr()?)
    }

    /// The hub's counters.
    pub fn stats(&self) -> Arc<HubStats> {
        self.stats.clone()
    }

    /// Serves clients until the task is dropped.
    pub async fn run(self) -> Result<()> {
        loop {
            let (sock, _) = self.listener.accept().await?;
            let _ = sock.set_nodelay(true);
            let channels = self.channels.clone();
            let stats = self.stats.clone();
            stats.clients.fetch_add(1, Ordering::Relaxed);
            tokio::spawn(async move {
                if let Err(e) = serve_client(sock, channels, stats).await {
                    eprintln!("vbus: client: {e:#}");
                }
            });
        }
    }
}

/// Starts a hub on `addr` in the background of the current runtime; returns its address and counters.
pub async fn spawn_hub(addr: &str) -> Result<(std::net::SocketAddr, Arc<HubStats>)> {
    let hub = Hub::bind(addr).await?;
    let local = hub.local_addr()?;
    let stats = hub.stats();
    tokio::spawn(hub.run());
    Ok((local, stats))
}

async fn read_msg(sock: &mut TcpStream, sp: &mut Splitter, pending: &mut Vec<String>) -> Result<Option<Msg>> {
    loop {
        if !pending.is_empty() {
            let m = pending.remove(0);
            return Ok(Some(socketcand::parse(&m)?));
        }
        let mut buf = [0u8; 512];
        let n = sock.read(&mut buf).await?;
        if n == 0 {
            return Ok(None);
        }
        let mut err = None;
        sp.feed(&buf[..n], |m| match m {
            Ok(s) => pending.push(s.to_string()),
            Err(e) => err = Some(e),
        });
        if let Some(e) = err {
            return Err(e.into());
        }
    }
}

async fn serve_client(mut sock: TcpStream, channels: Arc<Mutex<Channels>>, stats: Arc<HubStats>) -> Result<()> {
    sock.write_all(b"< hi >").await?;
    let mut sp = Splitter::default();
    let mut pending = Vec::new();
    let channel = match read_msg(&mut sock, &mut sp, &mut pending).await? {
        Some(Msg::Open(name)) => name,
        Some(other) => {
            sock.write_all(b"< error expected open >").await?;
            bail!("expected `< open BUS >`, got {other:?}");
        }
        None => return Ok(()),
    };
    sock.write_all(b"< ok >").await?;
    match read_msg(&mut sock, &mut sp, &mut pending).await? {
        Some(Msg::RawMode) => sock.write_all(b"< ok >").await?,
        Some(other) => {
            sock.write_all(b"< error only rawmode is supported >").await?;
            bail!("expected `< rawmode >`, got {other:?}");
        }
        None => return Ok(()),
    }

    let (tx, mut rx) = mpsc::channel::<(i64, CanFrame)>(CLIENT_QUEUE);
    let me = {
        let mut ch = channels.lock().expect("hub lock");
        ch.next_id += 1;
        let id = ch.next_id;
        ch.peers.entry(channel.clone()).or_default().push((id, tx));
        id
    };
    let (mut rd, mut wr) = sock.into_split();

    // Writer: drain everything queued into one buffer per wake-up, one write per batch.
    let writer = tokio::spawn(async move {
        let mut out = String::with_capacity(64 * 1024);
        while let Some((t, f)) = rx.recv().await {
            out.clear();
            socketcand::write_frame(&mut out, t, &f);
            while out.len() < 60 * 1024 {
                match rx.try_recv() {
                    Ok((t, f)) => socketcand::write_frame(&mut out, t, &f),
                    Err(_) => break,
                }
            }
            if wr.write_all(out.as_bytes()).await.is_err() {
                break;
            }
        }
    });

    let mut buf = vec![0u8; 64 * 1024];
    let mut peers_cache: Vec<Peer> = Vec::new();
    let result: Result<()> = async {
        for m in pending.drain(..) {
            deliver(&m, me, &channel, &channels, &stats, &mut peers_cache);
        }
        loop {
            let n = rd.read(&mut buf).await?;
            if n == 0 {
                return Ok(());
            }
            let mut msgs = Vec::new();
            sp.feed(&buf[..n], |m| msgs.push(m.map(str::to_string)));
            for m in msgs {
                match m {
                    Ok(s) => deliver(&s, me, &channel, &channels, &stats, &mut peers_cache),
                    Err(e) => eprintln!("vbus: bad input from client on `{channel}`: {e}"),
                }
            }
        }
    }
    .await;

    {
        let mut ch = channels.lock().expect("hub lock");
        if let Some(v) = ch.peers.get_mut(&channel) {
            v.retain(|(id, _)| *id != me);
        }
    }
    writer.abort();
    result
}

fn deliver(text: &str, me: u64, channel: &str, channels: &Mutex<Channels>, stats: &HubStats, peers: &mut Vec<Peer>) {
    let frame = match socketcand::parse(text) {
        Ok(Msg::Send(f)) => f,
        Ok(other) => {
            eprintln!("vbus: ignoring {other:?} on `{channel}`");
            return;
        }
        Err(e) => {
            eprintln!("vbus: bad message on `{channel}`: {e}");
            return;
        }
    };
    let t = now_ns();
    stats.frames_in.fetch_add(1, Ordering::Relaxed);
    peers.clear();
    if let Some(v) = channels.lock().expect("hub lock").peers.get(channel) {
        peers.extend(v.iter().filter(|(id, _)| *id != me).cloned());
    }
    for (_, tx) in peers.iter() {
        match tx.try_send((t, frame)) {
            Ok(()) => {
                stats.frames_out.fetch_add(1, Ordering::Relaxed);
            }
            Err(mpsc::error::TrySendError::Full(_)) => {
                stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(mpsc::error::TrySendError::Closed(_)) => {}
        }
    }
}

/// A client of a socketcand-protocol server (our hub or a real socketcand).
pub struct VbusClient {
    rd: tokio::net::tcp::OwnedReadHalf,
    wr: tokio::net::tcp::OwnedWriteHalf,
    sp: Splitter,
    queue: std::collections::VecDeque<Received>,
    out: String,
}

impl VbusClient {
    /// Connects to the hub at `addr` and opens `channel` in raw mode.
    pub async fn connect(addr: &str, channel: &str) -> Result<VbusClient> {
        let mut sock = TcpStream::connect(addr)
            .await
            .with_context(|| format!("vbus: cannot connect to {addr} (is `shovel bus serve` running?)"))?;
        let _ = sock.set_nodelay(true);
        let mut sp = Splitter::default();
        let mut pending = Vec::new();
        let expect = |got: Option<Msg>, want: Msg, step: &str| -> Result<()> {
            match got {
                Some(m) if m == want => Ok(()),
                other => bail!("vbus {addr}: {step}: expected {want:?}, got {other:?}"),
            }
        };
        expect(read_msg(&mut sock, &mut sp, &mut pending).await?, Msg::Hi, "greeting")?;
        sock.write_all(format!("< open {channel} >").as_bytes()).await?;
        expect(read_msg(&mut sock, &mut sp, &mut pending).await?, Msg::Ok, "open")?;
        sock.write_all(b"< rawmode >").await?;
        expect(read_msg(&mut sock, &mut sp, &mut pending).await?, Msg::Ok, "rawmode")?;
        let (rd, wr) = sock.into_split();
        let mut client = VbusClient {
            rd,
            wr,
            sp,
            queue: Default::default(),
            out: String::new(),
        };
        for m in pending {
            client.accept(&m)?;
        }
        Ok(client)
    }

    fn accept(&mut self, text: &str) -> Result<()> {
        match socketcand::parse(text)? {
            Msg::Frame { t_ns, frame } => self.queue.push_back(Received { t_ns, frame }),
            Msg::Error(e) => eprintln!("vbus: server reports error: {e}"),
            other => bail!("vbus: unexpected message {other:?}"),
        }
        Ok(())
    }

    /// Sends several frames in one write.
    pub async fn send_many(&mut self, frames: &[CanFrame]) -> Result<()> {
        self.out.clear();
        for f in frames {
            socketcand::write_send(&mut self.out, f);
        }
        self.wr.write_all(self.out.as_bytes()).await.context("vbus: send")?;
        Ok(())
    }

    /// Receives every frame already buffered, without waiting (after at least one `recv`).
    pub fn drain_buffered(&mut self, out: &mut Vec<Received>) {
        out.extend(self.queue.drain(..));
    }
}

impl CanBus for VbusClient {
    fn check(&self, frame: &CanFrame) -> Result<()> {
        let why = if frame.flags & crate::frame::RTR != 0 {
            Some("a remote frame")
        } else {
            frame.classic_problem()
        };
        match why {
            Some(why) => {
                bail!("vbus: only classic data frames can be sent (socketcand raw mode), not {why}: {frame:?}")
            }
            None => Ok(()),
        }
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        self.check(frame)?;
        self.send_many(std::slice::from_ref(frame)).await
    }

    async fn recv(&mut self) -> Result<Received> {
        loop {
            if let Some(r) = self.queue.pop_front() {
                return Ok(r);
            }
            let mut buf = [0u8; 16 * 1024];
            let n = self.rd.read(&mut buf).await.context("vbus: receive")?;
            if n == 0 {
                bail!("vbus: hub closed the connection");
            }
            let mut msgs = Vec::new();
            self.sp.feed(&buf[..n], |m| msgs.push(m.map(str::to_string)));
            for m in msgs {
                self.accept(&m?)?;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn three_clients_share_a_channel_and_not_another() {
        let (addr, stats) = spawn_hub("127.0.0.1:0").await.unwrap();
        let addr = addr.to_string();
        let mut a = VbusClient::connect(&addr, "can0").await.unwrap();
        let mut b = VbusClient::connect(&addr, "can0").await.unwrap();
        let mut c = VbusClient::connect(&addr, "can1").await.unwrap();
        let f = CanFrame::data_frame(0x18FF1081, true, &[1, 2, 3, 4, 5, 6, 7, 8]);
        a.send(&f).await.unwrap();
        let got = tokio::time::timeout(std::time::Duration::from_secs(2), b.recv())
            .await
            .unwrap()
            .unwrap();
        assert_eq!(got.frame, f);
        assert!((got.t_ns - now_ns()).abs() < 2_000_000_000);
        // The sender does not hear itself, and the other channel hears nothing.
        assert!(tokio::time::timeout(std::time::Duration::from_millis(100), a.recv())
            .await
            .is_err());
        assert!(tokio::time::timeout(std::time::Duration::from_millis(100), c.recv())
            .await
            .is_err());
        assert_eq!(stats.frames_in.load(Ordering::Relaxed), 1);
    }
}
