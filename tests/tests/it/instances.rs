//! Two `strider-server` processes on one PostgreSQL database (a throwaway cluster the test
//! starts), replay agents split across them (each with both URLs, in either order), and
//! one instance SIGKILLed ten times mid-walk and restarted behind its proxy. Every agent
//! must finish, every responder's track on the survivor must equal the offline
//! `strider-agent track` of its walk (nothing lost, nothing duplicated), and the survivor's
//! live feed must have shown every stride, the ones the killed instance stored included.

use crate::e2e::within;
use std::time::Duration;
use strider_e2e::postgres::Cluster;
use strider_e2e::*;

const WALKS: [&str; 4] = ["square", "rectangle", "j", "figure8"];
const KILLS: u32 = 10;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_instance_killed_ten_times_mid_walk_loses_nothing_the_survivor_shows() {
    within(Duration::from_secs(150), async {
        let bins = bins();
        let dir = tempfile::tempdir().expect("temp dir");
        let db = Cluster::shared().database();
        let mut walks = Vec::new();
        for path in WALKS {
            let walk = sim_walk(&bins, dir.path(), path).await;
            let t = token(
                &bins,
                &db,
                &["--role", "agent", "--responder", &walk.responder],
            )
            .await;
            walks.push((walk, t));
        }
        let commander = Commander::new(token(&bins, &db, &["--role", "commander"]).await);
        let log = |name: &str| dir.path().join(format!("{name}.log"));
        let first = Server::start(&bins, &db, &log("server-a-0")).await;
        let survivor = Server::start(&bins, &db, &log("server-b")).await;
        let proxy = Proxy::start(first.addr).await;
        let live = subscribe(&survivor.base, &commander.token).await;
        let mut agents = Vec::new();
        for (k, (walk, token)) in walks.iter().enumerate() {
            // half begin on the instance that will be killed, half on the survivor
            let servers = if k % 2 == 0 {
                format!("{},{}", proxy.base, survivor.base)
            } else {
                format!("{},{}", survivor.base, proxy.base)
            };
            let args = AgentArgs {
                server: servers,
                token: token.clone(),
                walk: walk.clone(),
                speed: "8".into(),
                outbox: dir.path().join(format!("outbox-{}", walk.responder)),
                extra: vec![],
                stdin: None,
            };
            agents.push(Agent::start(&bins, &args, &log(&walk.responder)));
        }
        let mut killed = first;
        let mut kills = 0;
        while kills < KILLS && agents.iter_mut().any(Agent::running) {
            tokio::time::sleep(Duration::from_millis(400)).await;
            proxy.cut();
            killed.kill().await;
            kills += 1;
            tokio::time::sleep(Duration::from_millis(300)).await;
            killed = Server::start(&bins, &db, &log(&format!("server-a-{kills}"))).await;
            proxy.resume(killed.addr);
        }
        assert!(
            kills >= 5,
            "only {kills} kills happened while the agents walked"
        );
        for (k, a) in agents.iter_mut().enumerate() {
            let code = a.wait(Duration::from_secs(60)).await;
            assert_eq!(
                code,
                Some(0),
                "agent {} exited {code:?}; its log:\n{}",
                walks[k].0.responder,
                std::fs::read_to_string(&a.log).unwrap_or_default()
            );
        }
        let mut counts = Vec::new();
        for (walk, _) in &walks {
            let offline = offline_track(&bins, walk).await;
            let on_survivor = commander.track_csv(&survivor.base, &walk.responder).await;
            assert_same_track(&walk.responder, &on_survivor, &offline);
            counts.push((walk.responder.clone(), stride_rows(&offline)));
        }
        await_live(&live, &counts, Duration::from_secs(10)).await;
        eprintln!("{kills} kills; strides per responder: {counts:?}");
        killed.kill().await;
        survivor.kill().await;
    })
    .await;
}
