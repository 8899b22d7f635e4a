//! SocketCAN on a real kernel vcan interface. This build machine's kernel has no CAN, so the outer
//! test boots a throwaway VM (QEMU, Debian kernel, busybox initramfs; recipe in
//! `../shared/reference/vcan-vm.md`) that runs this same test binary's inner test, which creates
//! vcan0 over netlink and sends frames between two `SocketCanBus` sockets. Where the kernel has CAN
//! the inner test runs directly; where neither CAN nor the VM tools exist, the tests say so.

use shovel::bus::socketcan::{kernel_supports_socketcan, SocketCanBus};
use shovel::bus::CanBus;
use shovel::frame::{CanFrame, RTR};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The marker the VM prints when the inner test passed.
const PASS: &str = "VCAN-INNER-PASSED";

#[test]
fn inner_vcan_round_trip_in_this_kernel() {
    if !kernel_supports_socketcan() {
        eprintln!("vcan: this kernel has no SocketCAN; the VM test runs this test inside a VM");
        return;
    }
    let iface = socketcan::CanInterface::open("vcan0")
        .or_else(|_| socketcan::CanInterface::create_vcan("vcan0", None))
        .expect("create vcan0 over netlink");
    iface.bring_up().expect("bring vcan0 up");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut a = SocketCanBus::open("vcan0").expect("open a");
        let mut b = SocketCanBus::open("vcan0").expect("open b");
        let frames = [
            CanFrame::data_frame(0x18FF1081, true, &[1, 2, 3, 4, 5, 6, 7, 8]),
            CanFrame::data_frame(0x123, false, &[0xAB]),
            CanFrame {
                id: 0x7FF,
                flags: RTR,
                len: 4,
                data: [0; 64],
            },
        ];
        for f in &frames {
            a.send(f).await.expect("send");
            let r = tokio::time::timeout(std::time::Duration::from_secs(2), b.recv())
                .await
                .expect("timely")
                .expect("recv");
            assert_eq!(r.frame, *f);
        }
    });
    println!("{PASS}");
}

fn find(dir: &Path, name: &str) -> Option<PathBuf> {
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let p = e.path();
        if p.is_dir() {
            if let Some(f) = find(&p, name) {
                return Some(f);
            }
        } else if p.file_name().is_some_and(|n| n.to_string_lossy().starts_with(name)) {
            return Some(p);
        }
    }
    None
}

fn vm_tools() -> Result<(PathBuf, String), String> {
    for tool in ["qemu-system-x86_64", "busybox", "cpio"] {
        if Command::new("sh")
            .arg("-c")
            .arg(format!("command -v {tool}"))
            .output()
            .map(|o| !o.status.success())
            .unwrap_or(true)
        {
            return Err(format!("{tool} not installed"));
        }
    }
    let kernel = std::fs::read_dir("/boot")
        .map_err(|e| e.to_string())?
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("vmlinuz-"))
        })
        .ok_or("no /boot/vmlinuz-* (Debian package linux-image-amd64)")?;
    let version = kernel
        .file_name()
        .unwrap()
        .to_string_lossy()
        .trim_start_matches("vmlinuz-")
        .to_string();
    Ok((kernel, version))
}

fn sh(cmd: &str) {
    let st = Command::new("sh").arg("-c").arg(cmd).status().expect("sh");
    assert!(st.success(), "{cmd}");
}

#[test]
fn socketcan_backend_on_vcan_in_a_vm() {
    if kernel_supports_socketcan() {
        eprintln!("vcan: this kernel has SocketCAN; the inner test ran directly");
        return;
    }
    let (kernel, version) = match vm_tools() {
        Ok(k) => k,
        Err(why) => {
            eprintln!("vcan: VM test not run here: {why} (.ci/run installs qemu-system-x86 linux-image-amd64 busybox-static cpio)");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("root");
    for d in ["bin", "proc", "sys", "dev", "tmp", "mods"] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    let busybox = String::from_utf8(
        Command::new("sh")
            .arg("-c")
            .arg("command -v busybox")
            .output()
            .unwrap()
            .stdout,
    )
    .unwrap();
    std::fs::copy(busybox.trim(), root.join("bin/busybox")).unwrap();
    let modules = Path::new("/lib/modules").join(&version).join("kernel");
    for m in ["can-dev.ko", "can.ko", "can-raw.ko", "vcan.ko"] {
        let src = find(&modules, m).unwrap_or_else(|| panic!("module {m} not in {}", modules.display()));
        let dst = root.join("mods").join(m);
        if src.extension().is_some_and(|e| e == "xz") {
            sh(&format!("xz -dc '{}' > '{}'", src.display(), dst.display()));
        } else if src.extension().is_some_and(|e| e == "zst") {
            sh(&format!("zstd -qdc '{}' > '{}'", src.display(), dst.display()));
        } else {
            std::fs::copy(&src, &dst).unwrap();
        }
    }
    // This very test binary, with the shared libraries it links, at their own paths.
    let exe = std::env::current_exe().unwrap();
    std::fs::copy(&exe, root.join("bin/t")).unwrap();
    let ldd = String::from_utf8(Command::new("ldd").arg(&exe).output().unwrap().stdout).unwrap();
    for lib in ldd.split_whitespace().filter(|w| w.starts_with('/')) {
        let dst = root.join(lib.trim_start_matches('/'));
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::copy(lib, &dst).unwrap();
    }
    let init = "#!/bin/busybox sh\n/bin/busybox --install -s /bin\nmount -t proc proc /proc\nmount -t sysfs sys /sys\nmount -t devtmpfs dev /dev\n\
        for m in can-dev can can-raw vcan; do insmod /mods/$m.ko; done\n\
        /bin/t --exact inner_vcan_round_trip_in_this_kernel --nocapture --test-threads 1\necho VM-EXIT=$?\npoweroff -f\n";
    std::fs::write(root.join("init"), init).unwrap();
    sh(&format!("chmod +x '{}/init'", root.display()));
    let initrd = dir.path().join("initrd.gz");
    sh(&format!(
        "cd '{}' && find . | cpio -o -H newc 2>/dev/null | gzip -1 > '{}'",
        root.display(),
        initrd.display()
    ));
    let out = Command::new("timeout")
        .args([
            "180",
            "qemu-system-x86_64",
            "-accel",
            "tcg",
            "-cpu",
            "max",
            "-m",
            "512",
            "-smp",
            "1",
            "-nographic",
            "-no-reboot",
            "-nodefaults",
        ])
        .args(["-serial", "stdio", "-display", "none", "-kernel"])
        .arg(&kernel)
        .arg("-initrd")
        .arg(&initrd)
        .args(["-append", "console=ttyS0 loglevel=3 panic=-1 rdinit=/init"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(PASS) && text.contains("VM-EXIT=0"),
        "the VM run failed:\n{text}"
    );
}
