//! Exact numbers: every double an agent sends is stored and served bit for bit, on either
//! backend: signed zeros, subnormals, the extremes of the accepted ranges, and doubles with
//! every bit of their mantissa in use (JSON read exactly, the store keeping each bit).

use crate::common::*;
use rand::{Rng, SeedableRng};
use reqwest::StatusCode;
use strider_protocol::{HeadingSource, MAX_STRIDE_COMPONENT_M, Seq, StrideFlags, WireStride};

/// How many random strides go through the server and back.
const STRIDES: u64 = 100_000;

/// A double in `[-max, max]`: often an edge (signed zeros, subnormals, the bounds), else a
/// random bit pattern or a uniform draw.
fn any_within(rng: &mut impl Rng, max: f64) -> f64 {
    let sign = if rng.random::<bool>() { -1.0 } else { 1.0 };
    match rng.random_range(0..12) {
        0 => -0.0,
        1 => 0.0,
        2 => sign * f64::from_bits(rng.random_range(1..1u64 << 52)),
        3 => sign * f64::from_bits(1),
        4 => sign * max,
        5 => sign * f64::MIN_POSITIVE,
        6 | 7 => rng.random_range(-max..=max),
        _ => loop {
            let x = f64::from_bits(rng.random::<u64>());
            if x.is_finite() && x.abs() <= max {
                break x;
            }
        },
    }
}

/// Stride `seq`: times in order (sometimes equal), every other double from [`any_within`].
fn random_stride(rng: &mut impl Rng, seq: u64) -> WireStride {
    let t_start_s = seq as f64 * 0.5 + rng.random::<f64>() * 0.1;
    let t_depart_s = if rng.random_range(0..8) == 0 {
        t_start_s
    } else {
        t_start_s + rng.random::<f64>() * 0.2
    };
    let t_end_s = t_depart_s + rng.random::<f64>() * 0.2;
    WireStride {
        seq: Seq::new(seq).expect("a seq"),
        agent_time_ms: 1_700_000_000_000 + seq as i64 * 500,
        t_start_s,
        t_depart_s,
        t_end_s,
        dn_m: any_within(rng, MAX_STRIDE_COMPONENT_M),
        de_m: any_within(rng, MAX_STRIDE_COMPONENT_M),
        du_m: any_within(rng, MAX_STRIDE_COMPONENT_M),
        heading_rad: any_within(rng, std::f64::consts::PI),
        heading_source: if rng.random::<bool>() {
            HeadingSource::Magnetometer
        } else {
            HeadingSource::Gyroscope
        },
        flags: StrideFlags::NONE,
        gait: Some(strider_protocol::Gait::Walk),
    }
}

#[tokio::test]
async fn every_double_an_agent_sends_comes_back_bit_for_bit() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(18);
    let sent: Vec<WireStride> = (1..=STRIDES).map(|q| random_stride(&mut rng, q)).collect();
    for batch in sent.chunks(500) {
        let (status, body) = s.ingest("ana", id, batch).await;
        assert_eq!(status, StatusCode::OK, "{body}");
    }
    let mut got = Vec::new();
    let mut cursor = String::new();
    loop {
        let (status, page) = s
            .get(&format!("/api/v1/responders/ana/track?limit=10000{cursor}"))
            .await;
        assert_eq!(status, StatusCode::OK, "{page}");
        got.extend(page["points"].as_array().expect("points").iter().cloned());
        match page["next_cursor"].as_str() {
            Some(c) => cursor = format!("&cursor={c}"),
            None => break,
        }
    }
    assert_eq!(got.len() as u64, STRIDES);
    let number = |v: &serde_json::Value, what: &str| {
        v.as_f64()
            .unwrap_or_else(|| panic!("{what} is a number: {v}"))
            .to_bits()
    };
    let mut mismatched = Vec::new();
    for (w, p) in sent.iter().zip(&got) {
        assert_eq!(p["seq"], w.seq.get());
        let want = w.doubles().map(|(_, v)| v.to_bits());
        let served = [
            number(&p["t_start_s"], "t_start_s"),
            number(&p["t_depart_s"], "t_depart_s"),
            number(&p["t_s"], "t_s"),
            number(&p["delta_m"][0], "dn_m"),
            number(&p["delta_m"][1], "de_m"),
            number(&p["delta_m"][2], "du_m"),
            number(&p["heading_rad"], "heading_rad"),
        ];
        for (k, (a, b)) in want.iter().zip(&served).enumerate() {
            if a != b {
                mismatched.push((w.seq.get(), k, f64::from_bits(*a), f64::from_bits(*b)));
            }
        }
    }
    assert!(
        mismatched.is_empty(),
        "{} of {} doubles differ; the first: {:?}",
        mismatched.len(),
        STRIDES * 7,
        &mismatched[..mismatched.len().min(5)]
    );
    s.stop().await;
}
