//! `mapwright serve`: the HTTP server. Sessions live in an embedded SQLite
//! database ([`store`]) and a directory each; a session's run is an engine
//! thread fed as its log arrives ([`jobs`]); [`api`] is the REST surface.

pub mod api;
pub mod frame_file;
pub mod ingest;
pub mod jobs;
pub mod live;
pub mod store;
pub mod viewer;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use axum::Router;
use axum::routing::{get, post, put};

/// Arguments of `serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Data directory: the database, uploaded logs, results.
    #[arg(long, default_value = "mapwright-data")]
    pub data: PathBuf,
    /// Token required for writes (`Authorization: Bearer <token>`); also
    /// read from MAPWRIGHT_TOKEN.
    #[arg(long, env = "MAPWRIGHT_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Require the token for reads too.
    #[arg(long, requires = "token")]
    pub private: bool,
    /// Largest log upload accepted, bytes.
    #[arg(long, default_value_t = 2 << 30)]
    pub max_upload_bytes: u64,
    /// Sessions whose engines run at once (default: the number of cores);
    /// more wait as `queued`.
    #[arg(long)]
    pub workers: Option<usize>,
    /// A log to create a finished-on-arrival session from when the data
    /// directory has no sessions (the bundled sample, for a first look).
    #[arg(long)]
    pub sample: Option<PathBuf>,
    /// The built web app (`index.html` and `pkg/`), served at `/`.
    #[arg(long, env = "MAPWRIGHT_WEB", default_value = "web/dist")]
    pub web: PathBuf,
}

/// What every handler shares.
#[derive(Debug)]
pub struct App {
    /// Sessions and events.
    pub store: Arc<store::Store>,
    /// Running sessions.
    pub jobs: Arc<jobs::Jobs>,
    /// Write (and, if private, read) token.
    pub token: Option<String>,
    /// Reads need the token too.
    pub private: bool,
    /// Upload limit, bytes.
    pub max_upload_bytes: u64,
}

/// The router, for the server and for tests: the API, and the web app
/// from `web` (a placeholder page if it has not been built).
pub fn router(app: Arc<App>, web: &std::path::Path) -> Router {
    let routes = Router::new()
        .route("/api/sessions", post(api::create).get(api::list))
        .route("/api/sessions/{id}", get(api::get).delete(api::delete))
        .route("/api/sessions/{id}/log", put(api::upload))
        .route("/api/sessions/{id}/rerun", post(api::rerun))
        .route("/api/sessions/{id}/live", get(viewer::live))
        .route("/api/sessions/{id}/ingest", get(ingest::ingest))
        .route("/api/sessions/{id}/submaps", get(api::submaps))
        .route("/api/sessions/{id}/submaps/{file}", get(api::submap_png))
        .route("/api/openapi.json", get(openapi))
        .route("/api/sessions/{id}/{file}", get(api::download))
        .with_state(app);
    if web.join("index.html").is_file() {
        routes.fallback_service(tower_http::services::ServeDir::new(web))
    } else {
        routes.route("/", get(index))
    }
}

async fn openapi() -> impl axum::response::IntoResponse {
    (
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        include_str!("openapi.json"),
    )
}

async fn index() -> &'static str {
    "Mapwright server. The web app is not built (scripts/build_web.sh builds it into web/dist, \
     or pass --web DIR); the REST API is at /api/sessions.\n"
}

/// Runs `serve` until Ctrl-C.
pub fn run(args: Args) -> anyhow::Result<()> {
    let store = Arc::new(store::Store::open(&args.data)?);
    let interrupted = store.mark_interrupted()?;
    if interrupted > 0 {
        eprintln!(
            "{interrupted} session(s) were running when the server last stopped: marked interrupted (POST .../rerun to finish them)"
        );
    }
    let workers = args
        .workers
        .unwrap_or_else(|| mapwright_engine::parallel::thread_count(0));
    let jobs = Arc::new(jobs::Jobs::new(store.clone(), workers));
    let app = Arc::new(App {
        store,
        jobs,
        token: args.token.filter(|t| !t.is_empty()),
        private: args.private,
        max_upload_bytes: args.max_upload_bytes,
    });
    if let Some(sample) = &args.sample {
        seed_sample(&app, sample)?;
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(args.addr)
            .await
            .with_context(|| format!("cannot listen on {}", args.addr))?;
        let addr = listener.local_addr()?;
        println!("Mapwright is serving on http://{addr}/");
        if !args.web.join("index.html").is_file() {
            eprintln!(
                "no web app at {} (scripts/build_web.sh builds it): serving the API only",
                args.web.display()
            );
        }
        axum::serve(listener, router(app, &args.web))
            .with_graceful_shutdown(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await?;
        anyhow::Ok(())
    })
}

/// With an empty data directory, runs a session on `sample` so the first
/// page shows a map.
fn seed_sample(app: &App, sample: &std::path::Path) -> anyhow::Result<()> {
    if !app.store.list()?.is_empty() {
        return Ok(());
    }
    let name = sample
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("sample");
    let config = mapwright_engine::slam::SlamConfig::default();
    let id = app.store.create(name, "baseline", &config.to_toml())?;
    let dir = app.store.dir(&id);
    std::fs::copy(sample, dir.join("log"))
        .with_context(|| format!("cannot copy {}", sample.display()))?;
    let file = std::fs::File::open(dir.join("log"))?;
    let size = file.metadata().map(|m| m.len()).ok();
    app.store.set_log_bytes(&id, size.unwrap_or(0))?;
    app.jobs
        .start(&id, config, jobs::Source::Bytes(Box::new(file)), size)?;
    Ok(())
}
