//! Ingest over HTTPS against plain HTTP, in the same run on the same machine: 10 clients
//! posting batches of 500 strides (an outbox catching up), and 50 clients posting batches
//! of 10 (agents walking), each over its kept-alive connections, on a fresh SQLite
//! database each time. Runs alternate plain and TLS, 5 of each; medians. The target: TLS
//! within 20 % of plain.
//!
//! `STRIDER_BENCH_SMOKE=1` (see `common::smoke`): 2 clients x 2 batches of 500 and 4 x 5
//! of 10, one run of each.
//!
//! `cargo bench -p strider-server --bench tls`

mod common;

use std::sync::Arc;
use strider_server::store;
use strider_server::tls::{Tls, self_signed};

async fn once(tls: Option<(&Arc<Tls>, &str)>, clients: usize, batch: u64, batches: u64) -> f64 {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = store::Backend::Sqlite(dir.path().join("bench.db"));
    let builder = reqwest::Client::builder().pool_max_idle_per_host(clients);
    let (bench, http) = match tls {
        None => (common::start_on(db, dir, clients).await, builder),
        Some((tls, ca)) => {
            let ca = reqwest::Certificate::from_pem(ca.as_bytes()).expect("ca");
            let http = builder
                .tls_built_in_root_certs(false)
                .add_root_certificate(ca);
            (
                common::start_tls(db, dir, clients, Arc::clone(tls)).await,
                http,
            )
        }
    };
    let http = http.build().expect("client");
    let (rate, _) = common::post_batches(&bench, &http, batch, batches).await;
    bench.stop().await;
    rate
}

fn main() {
    common::announce();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let made = self_signed("Bench CA", &["localhost".to_owned()]).expect("certificates");
    let dir = tempfile::tempdir().expect("tempdir");
    let (cert, key) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    std::fs::write(&cert, &made.cert_pem).expect("write");
    std::fs::write(&key, &made.key_pem).expect("write");
    let tls = Arc::new(Tls::load(&cert, &key).expect("load"));
    rt.block_on(async {
        let settings = common::sized(
            [(10usize, 500u64, 20u64), (50, 10, 200)],
            [(2, 500, 2), (4, 10, 5)],
        );
        for (clients, batch, batches) in settings {
            let (mut plain, mut secure) = (Vec::new(), Vec::new());
            for _ in 0..common::sized(5, 1) {
                plain.push(once(None, clients, batch, batches).await);
                secure.push(once(Some((&tls, &made.ca_pem)), clients, batch, batches).await);
            }
            let (p, s) = (common::median(plain.clone()), common::median(secure.clone()));
            println!(
                "{clients} clients x batches of {batch}: plain {p:.0} strides/s, TLS {s:.0} strides/s: \
                 TLS at {:.1} % of plain (target: at least 80 %); runs plain {plain:.0?}, TLS {secure:.0?}",
                100.0 * s / p
            );
        }
    });
}
