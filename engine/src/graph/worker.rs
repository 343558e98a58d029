//! The pose graph on a background thread, so that loop-closure search and
//! optimisation never stall local SLAM.
//!
//! The worker applies inputs strictly in the order sent and triggers
//! optimisation by node count, never by wall time, so a run is deterministic
//! however the two threads are scheduled.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::thread::JoinHandle;

use super::optimizer::OptimizeSummary;
use super::pose_graph::{GraphUpdate, NodeInput, PoseGraph, PoseGraphConfig};
use crate::geometry::Rigid2;
use crate::grid::submaps::Submap;

enum Input {
    Node(Box<NodeInput>),
    SubmapFinished(Arc<Submap>),
}

/// What the worker reports back.
#[derive(Debug, Clone)]
pub enum GraphEvent {
    /// A loop closure was found.
    LoopClosure {
        /// Node index.
        node: usize,
        /// Submap index.
        submap: usize,
        /// Match score.
        score: f64,
    },
    /// The graph was optimised.
    Optimized {
        /// Node poses after optimisation (time, pose).
        nodes: Vec<(i64, Rigid2)>,
        /// Submap poses after optimisation.
        submaps: Vec<Rigid2>,
        /// The optimiser's summary.
        summary: OptimizeSummary,
    },
}

/// A handle on the worker thread.
pub struct GraphWorker {
    tx: Option<Sender<Input>>,
    events: Receiver<GraphEvent>,
    handle: Option<JoinHandle<PoseGraph>>,
}

fn report(graph: &PoseGraph, update: GraphUpdate, out: &Sender<GraphEvent>) {
    for (node, submap, score) in update.loop_closures {
        let _ = out.send(GraphEvent::LoopClosure {
            node,
            submap,
            score,
        });
    }
    if let Some(summary) = update.optimized {
        let _ = out.send(GraphEvent::Optimized {
            nodes: graph.node_poses(),
            submaps: graph.submap_poses(),
            summary,
        });
    }
}

impl GraphWorker {
    /// Starts the worker thread.
    pub fn start(cfg: PoseGraphConfig) -> std::io::Result<Self> {
        let (tx, rx) = channel::<Input>();
        let (out_tx, events) = channel();
        let handle = std::thread::Builder::new()
            .name("mapwright-pose-graph".into())
            .spawn(move || {
                let mut graph = PoseGraph::new(cfg);
                loop {
                    // Idle: run the searches queued so far before waiting.
                    let input = match rx.try_recv() {
                        Ok(input) => input,
                        Err(TryRecvError::Empty) => {
                            let update = graph.flush();
                            report(&graph, update, &out_tx);
                            match rx.recv() {
                                Ok(input) => input,
                                Err(_) => break,
                            }
                        }
                        Err(TryRecvError::Disconnected) => break,
                    };
                    let update = match input {
                        Input::Node(n) => graph.add_node(*n),
                        Input::SubmapFinished(s) => graph.finish_submap(s),
                    };
                    report(&graph, update, &out_tx);
                }
                let update = graph.optimize(true);
                report(&graph, update, &out_tx);
                graph
            })?;
        Ok(Self {
            tx: Some(tx),
            events,
            handle: Some(handle),
        })
    }

    /// Queues a node.
    pub fn add_node(&self, node: NodeInput) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Input::Node(Box::new(node)));
        }
    }

    /// Queues a finished submap.
    pub fn submap_finished(&self, submap: Arc<Submap>) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Input::SubmapFinished(submap));
        }
    }

    /// Events reported so far, without waiting.
    pub fn poll(&self) -> Vec<GraphEvent> {
        self.events.try_iter().collect()
    }

    /// Waits for the queue to drain and the final optimisation; returns the
    /// graph and the events not yet polled. `None` if the worker panicked.
    pub fn finish(mut self) -> Option<(PoseGraph, Vec<GraphEvent>)> {
        self.tx.take();
        let graph = self.handle.take()?.join().ok()?;
        let events = self.events.try_iter().collect();
        Some((graph, events))
    }
}
