//! Tracks whose cost does not grow with history: positions stored with the strides (filled
//! when a gap closes), pages read by keyset, exports streamed a page at a time, a restart
//! that reads only the live state, and databases from before the positions were stored.

use crate::common::{TestServer, stride, strides};
use reqwest::StatusCode;
use serde_json::Value;
use std::collections::BTreeMap;
use strider_protocol::WireStride;

/// More strides than one page of the store holds (`track::PAGE_ROWS`), so that every
/// export crosses pages.
const N: u64 = 2_600;

/// The running sums of `present` in seq order, by seq: what a track's positions are.
fn expected_sums(present: &BTreeMap<u64, WireStride>) -> BTreeMap<u64, [f64; 3]> {
    let mut sum = [0.0f64; 3];
    present
        .iter()
        .map(|(seq, w)| {
            sum[0] += w.dn_m;
            sum[1] += w.de_m;
            sum[2] += w.du_m;
            (*seq, sum)
        })
        .collect()
}

/// `responder`'s JSON track points by seq: north, east, up.
async fn positions(s: &TestServer, responder: &str, query: &str) -> BTreeMap<u64, [f64; 3]> {
    let (status, body) = s
        .get(&format!(
            "/api/v1/responders/{responder}/track?limit=10000{query}"
        ))
        .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    body["points"]
        .as_array()
        .expect("points")
        .iter()
        .map(|p| {
            let q = &p["position"];
            let f = |k: &str| q[k].as_f64().expect("a number");
            (
                p["seq"].as_u64().expect("seq"),
                [f("north_m"), f("east_m"), f("up_m")],
            )
        })
        .collect()
}

fn assert_close(got: &BTreeMap<u64, [f64; 3]>, want: &BTreeMap<u64, [f64; 3]>) {
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (seq, w) in want {
        let g = got[seq];
        for k in 0..3 {
            assert!((g[k] - w[k]).abs() < 1e-9, "seq {seq}: {g:?} != {w:?}");
        }
    }
}

/// Every format of `responder`'s track, with `query`: JSON points, CSV, and the
/// GeoJSON geometry and properties without the names.
async fn exports(s: &TestServer, responder: &str, query: &str) -> (Value, String, Value, Value) {
    let base = format!("/api/v1/responders/{responder}/track?limit=10000{query}");
    let (status, json) = s.get(&base).await;
    assert_eq!(status, StatusCode::OK, "{json}");
    let (status, csv) = s.get_text(&format!("{base}&format=csv")).await;
    assert_eq!(status, StatusCode::OK, "{csv}");
    let (status, geo) = s.get(&format!("{base}&format=geojson")).await;
    assert_eq!(status, StatusCode::OK, "{geo}");
    let feature = &geo["features"][0];
    let mut props = feature["properties"].clone();
    let props_map = props.as_object_mut().expect("properties");
    props_map.remove("responder");
    props_map.remove("session_id");
    // the time of arrival is each server's own
    let mut points = json["points"].clone();
    for p in points.as_array_mut().expect("points") {
        p.as_object_mut().expect("a point").remove("received_ms");
    }
    (points, csv, feature["geometry"].clone(), props)
}

/// bo's strides arrive out of order, with gaps that close over strides stored long before
/// and over earlier pages; ana's in order. While a gap is open, the positions above it are
/// the sums of the strides present; once every gap is closed, every export of bo's track
/// is ana's, bit for bit, and so is the live view.
#[tokio::test]
async fn a_track_stored_out_of_order_is_the_in_order_track_once_the_gaps_close() {
    let s = TestServer::start().await;
    let ana = s.session("ana").await;
    let bo = s.session("bo").await;
    for from in (1..=N).step_by(500) {
        let (status, body) = s
            .ingest("ana", ana, &strides(from, (from + 499).min(N)))
            .await;
        assert_eq!(status, StatusCode::OK, "{body}");
    }
    let mut present = BTreeMap::new();
    // 2001..=2600 first, then 1..=500, then 1001..=2000 (two gaps open), then 501..=1000
    for (from, to, acked) in [
        (2001, 2600, 0),
        (1, 500, 500),
        (1001, 2000, 500),
        (501, 1000, N),
    ] {
        let batch = strides(from, to);
        let mut ack = Value::Null;
        for chunk in batch.chunks(500) {
            let (status, body) = s.ingest("bo", bo, chunk).await;
            assert_eq!(status, StatusCode::OK, "{body}");
            ack = body;
        }
        assert_eq!(ack["acked_through"], acked, "{ack}");
        present.extend(batch.into_iter().map(|w| (w.seq.get(), w)));
        if acked != N {
            let want = expected_sums(&present);
            assert_close(&positions(&s, "bo", "").await, &want);
            // a time window that starts inside the stored prefix and ends above a gap
            let window: BTreeMap<_, _> = want
                .iter()
                .filter(|(seq, _)| (300..=2300).contains(*seq))
                .map(|(k, v)| (*k, *v))
                .collect();
            // stride k ends at k + 1 s
            let query = "&from_t=301&to_t=2301";
            assert_close(&positions(&s, "bo", query).await, &window);
            // and pages of 700 by cursor give the same points
            let mut paged = BTreeMap::new();
            let mut cursor = String::new();
            loop {
                let (status, body) = s
                    .get(&format!(
                        "/api/v1/responders/bo/track?limit=700{query}{cursor}"
                    ))
                    .await;
                assert_eq!(status, StatusCode::OK, "{body}");
                for p in body["points"].as_array().expect("points") {
                    paged.insert(p["seq"].as_u64().expect("seq"), p["position"].clone());
                }
                match body["next_cursor"].as_str() {
                    Some(c) => cursor = format!("&cursor={c}"),
                    None => break,
                }
            }
            assert_eq!(
                paged.keys().collect::<Vec<_>>(),
                window.keys().collect::<Vec<_>>()
            );
        }
    }
    // a duplicate of a stride stored long ago is still a duplicate, not a new row
    let (status, body) = s.ingest("bo", bo, &[stride(7)]).await;
    assert_eq!(
        (status, body["duplicates"].as_u64()),
        (StatusCode::OK, Some(1))
    );
    for query in ["", "&from_seq=999&to_seq=2100", "&from_t=1500.5"] {
        let (a, b) = (
            exports(&s, "ana", query).await,
            exports(&s, "bo", query).await,
        );
        let (pa, pb) = (a.0.as_array().expect("a"), b.0.as_array().expect("b"));
        assert_eq!(pa.len(), pb.len(), "{query}");
        if let Some(i) = (0..pa.len()).find(|&i| pa[i] != pb[i]) {
            panic!("JSON point {i}, {query}: {} != {}", pa[i], pb[i]);
        }
        assert!(a.1 == b.1, "CSV, {query}");
        assert!(a.2 == b.2, "GeoJSON geometry, {query}");
        assert!(a.3 == b.3, "GeoJSON properties, {query}");
    }
    let lines = exports(&s, "ana", "").await.1.lines().count();
    assert_eq!(
        lines as u64,
        N + 2,
        "the header, the standing start and every stride"
    );
    let view = |v: Value| {
        let mut v = v;
        let o = v.as_object_mut().expect("a view");
        for k in [
            "name",
            "session_id",
            "last_contact_ms",
            "last_stride_ms",
            "status",
        ] {
            o.remove(k);
        }
        v
    };
    let (_, a) = s.get("/api/v1/responders/ana").await;
    let (_, b) = s.get("/api/v1/responders/bo").await;
    assert_eq!(a["strides"], N);
    // the live feed adds in arrival order: the same strides, the same place to 1e-9 m
    let (pa, pb) = (&a["position"], &b["position"]);
    for k in ["north_m", "east_m", "up_m"] {
        let (x, y) = (pa[k].as_f64().expect("m"), pb[k].as_f64().expect("m"));
        assert!((x - y).abs() < 1e-9, "{k}: {x} != {y}");
    }
    let (mut a, mut b) = (view(a), view(b));
    a["position"] = Value::Null;
    b["position"] = Value::Null;
    a["distance_m"] = Value::Null;
    b["distance_m"] = Value::Null;
    assert_eq!(a, b);
    s.stop().await;
}

/// Every responder's view, without its connectivity and last contact (a new process's
/// count from the stored contact, which is the writer's clock reading, not the request's
/// first one: a millisecond apart).
async fn views(s: &TestServer) -> Value {
    let (status, mut body) = s.get("/api/v1/responders").await;
    assert_eq!(status, StatusCode::OK, "{body}");
    for r in body.as_array_mut().expect("views") {
        let r = r.as_object_mut().expect("view");
        r.remove("status");
        r.remove("last_contact_ms");
    }
    body
}

/// A restart with a gap still open rebuilds every responder's live view from the stored
/// sums, the strides above the gap and the session rows: the same view as before it.
#[tokio::test]
async fn a_restart_rebuilds_the_live_view_without_reading_the_history() {
    let s = TestServer::start().await;
    let ana = s.session("ana").await;
    let bo = s.session("bo").await;
    for (from, to) in [(1, 500), (501, 1000), (1201, 1300)] {
        let (status, body) = s.ingest("ana", ana, &strides(from, to)).await;
        assert_eq!(status, StatusCode::OK, "{body}");
    }
    // bo's latest strides have no motion class: its class is the one of seq 40
    let mut old = strides(1, 40);
    old.extend((41..=60).map(|seq| WireStride {
        gait: None,
        ..stride(seq)
    }));
    assert_eq!(s.ingest("bo", bo, &old).await.0, StatusCode::OK);
    let before = views(&s).await;
    assert_eq!(before[0]["strides"], 1100, "{before}");
    assert_eq!(before[0]["last_seq"], 1300, "{before}");
    assert_eq!(before[1]["gait"], "walk", "{before}");
    let s = s.restart(|_| {}).await;
    let after = views(&s).await;
    assert_eq!(after, before);
    // and the gap closes after the restart: the positions are the in-order ones
    assert_eq!(
        s.ingest("ana", ana, &strides(1001, 1200)).await.0,
        StatusCode::OK
    );
    let present = strides(1, 1300)
        .into_iter()
        .map(|w| (w.seq.get(), w))
        .collect();
    assert_close(&positions(&s, "ana", "").await, &expected_sums(&present));
    s.stop().await;
}

/// A database written before the positions were stored (every migration up to the one
/// that adds them, strides inserted as that server did) is given its sums once at start:
/// its track is the same as one ingested today.
#[tokio::test]
async fn a_database_from_before_the_stored_positions_gets_them_at_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("strider.db");
    let (commander, agents) = crate::common::tokens(&db, &["ana", "bo"]).await;
    // a copy of the database as it was: drop the tables and run the older migrations
    let old = tempfile::tempdir().expect("tempdir");
    let migrations = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../migrations/sqlite");
    for entry in std::fs::read_dir(&migrations).expect("the migrations") {
        let path = entry.expect("an entry").path();
        let name = path
            .file_name()
            .expect("a name")
            .to_string_lossy()
            .into_owned();
        if name.as_str() < "20261219000000" {
            std::fs::copy(&path, old.path().join(&name)).expect("copied");
        }
    }
    let legacy = dir.path().join("legacy.db");
    let mut conn = <sqlx::sqlite::SqliteConnection as sqlx::Connection>::connect_with(
        &sqlx::sqlite::SqliteConnectOptions::new()
            .filename(&legacy)
            .create_if_missing(true),
    )
    .await
    .expect("open");
    sqlx::migrate::Migrator::new(old.path())
        .await
        .expect("the older migrations")
        .run(&mut conn)
        .await
        .expect("migrated");
    let setup = [
        "INSERT INTO responders (name, created_ms) VALUES ('ana', 0)",
        "INSERT INTO sessions (responder, agent_started_ms, north, created_ms, last_contact_ms, \
         acked_through, max_seq) VALUES ('ana', 1, 'true', 0, 0, 1500, 1700)",
    ];
    for sql in setup {
        sqlx::query(sql).execute(&mut conn).await.expect(sql);
    }
    let old_strides: Vec<WireStride> = strides(1, 1500)
        .into_iter()
        .chain(strides(1601, 1700))
        .collect();
    for w in &old_strides {
        sqlx::query(
            "INSERT INTO strides (session_id, seq, agent_time_ms, t_start_s, t_depart_s, t_end_s, \
             dn_m, de_m, du_m, heading_rad, heading_source, flags, received_ms, gait, step_ms) \
             VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'gyroscope', 0, 5, 'walk', 5)",
        )
        .bind(w.seq.as_i64())
        .bind(w.agent_time_ms)
        .bind(w.t_start_s)
        .bind(w.t_depart_s)
        .bind(w.t_end_s)
        .bind(w.dn_m)
        .bind(w.de_m)
        .bind(w.du_m)
        .bind(w.heading_rad)
        .execute(&mut conn)
        .await
        .expect("a stride");
    }
    // the tokens of the fresh database, onto the old one
    sqlx::query("ATTACH DATABASE ? AS fresh")
        .bind(db.to_string_lossy().into_owned())
        .execute(&mut conn)
        .await
        .expect("attach");
    sqlx::query("INSERT INTO responders SELECT * FROM fresh.responders WHERE name <> 'ana'")
        .execute(&mut conn)
        .await
        .expect("responders");
    sqlx::query("INSERT INTO tokens SELECT * FROM fresh.tokens")
        .execute(&mut conn)
        .await
        .expect("tokens");
    drop(conn);
    std::fs::rename(&legacy, &db).expect("the old database in place");
    let s = TestServer::launch(strider_server::Config::new(&db), dir, commander, agents).await;
    let (_, view) = s.get("/api/v1/responders/ana").await;
    assert_eq!(view["strides"], 1600, "{view}");
    assert_eq!(view["last_stride_ms"], 5, "{view}");
    assert_eq!(view["gait"], "walk", "{view}");
    let present: BTreeMap<u64, WireStride> =
        old_strides.iter().map(|w| (w.seq.get(), *w)).collect();
    assert_close(&positions(&s, "ana", "").await, &expected_sums(&present));
    // the same strides ingested today give the same CSV
    let bo = s.session("bo").await;
    for chunk in old_strides.chunks(500) {
        assert_eq!(s.ingest("bo", bo, chunk).await.0, StatusCode::OK);
    }
    let (_, a) = s.get_text("/api/v1/responders/ana/track?format=csv").await;
    let (_, b) = s.get_text("/api/v1/responders/bo/track?format=csv").await;
    assert_eq!(a, b);
    s.stop().await;
}

/// Every value a stride can hold comes back from the store bit for bit, on either backend
/// (PostgreSQL's batches go in by binary COPY): signed zeros, the smallest subnormal, the
/// largest finite, sums that need every bit, and every optional column both present and
/// absent.
#[tokio::test]
async fn the_store_keeps_every_bit_of_a_stride() {
    use strider_server::store::{self, Connection, StoredStride, Sums};
    let dir = tempfile::tempdir().expect("tempdir");
    let backend = crate::common::fresh_backend(dir.path());
    let mut conn = store::open_writer(backend).await.expect("open");
    let odd = [
        1.0 / 3.0,
        0.0,
        f64::MIN_POSITIVE / 4.0,
        -f64::MAX,
        0.1 + 0.2,
        -1e-300,
    ];
    let rows: Vec<StoredStride> = (1..=130u64)
        .map(|seq| {
            let k = seq as usize;
            let mut w = stride(seq);
            w.dn_m = odd[k % odd.len()];
            w.de_m = odd[(k + 1) % odd.len()];
            w.du_m = odd[(k + 2) % odd.len()];
            w.heading_rad = -std::f64::consts::PI + seq as f64 * 1e-9;
            w.t_depart_s = w.t_start_s + odd[(k + 3) % odd.len()].abs().min(0.5);
            w.heading_source = if seq % 2 == 0 {
                strider_protocol::HeadingSource::Magnetometer
            } else {
                strider_protocol::HeadingSource::Gyroscope
            };
            w.flags = strider_protocol::StrideFlags::from_bits_retain((seq % 8) as u8);
            w.gait = (seq % 3 != 0).then_some(strider_protocol::Gait::Crawl);
            StoredStride {
                stride: w,
                received_ms: -(seq as i64),
                step_ms: (seq % 4 != 0).then_some(i64::MAX - seq as i64),
                sums: (seq % 5 != 0).then_some(Sums {
                    north_m: odd[k % odd.len()],
                    east_m: -0.0,
                    up_m: f64::MAX,
                    distance_m: seq as f64 / 3.0,
                }),
            }
        })
        .collect();
    // the same statements on either connection type
    macro_rules! session {
        ($c:expr) => {{
            sqlx::query("INSERT INTO responders (name, created_ms) VALUES ('bits', 0)")
                .execute(&mut *$c)
                .await
                .expect("responder");
            sqlx::query_scalar::<_, i64>(
                "INSERT INTO sessions (responder, agent_started_ms, north, created_ms, \
                 last_contact_ms) VALUES ('bits', 0, 'true', 0, 0) RETURNING id",
            )
            .fetch_one(&mut *$c)
            .await
            .expect("session")
        }};
    }
    let session = match &mut conn {
        Connection::Sqlite(c) => session!(c),
        Connection::Postgres(c) => session!(c),
    };
    // two batches, the first longer than one SQLite statement
    for part in [&rows[..100], &rows[100..]] {
        store::strides::insert_strides(conn.conn(), session, part)
            .await
            .expect("insert");
    }
    let back = store::strides::range(conn.conn(), session, 0, 1_000, 1_000)
        .await
        .expect("read");
    assert_eq!(back.len(), rows.len());
    let bits = |s: &StoredStride| {
        let w = &s.stride;
        (
            w.seq,
            w.agent_time_ms,
            w.doubles().map(|(_, v)| v.to_bits()),
            w.heading_source,
            w.flags,
            w.gait,
            s.received_ms,
            s.step_ms,
            s.sums
                .map(|m| [m.north_m, m.east_m, m.up_m, m.distance_m].map(f64::to_bits)),
        )
    };
    for (sent, got) in rows.iter().zip(&back) {
        assert_eq!(bits(sent), bits(got), "seq {}", sent.stride.seq);
    }
    // a stored seq again is refused, and the connection stays usable
    let failed = store::strides::insert_strides(conn.conn(), session, &rows[..1]).await;
    assert!(failed.is_err(), "a stored seq is refused");
    let again = store::strides::range(conn.conn(), session, 0, 1_000, 1_000)
        .await
        .expect("the connection still answers");
    assert_eq!(again.len(), rows.len());
}
