//! The arbitration board (an iceoryx2 blackboard): which source of each topic consumers act
//! on, before and after a switch cycle; the launcher alone writes it.

use super::*;

pub(crate) fn board_name() -> Result<ServiceName> {
    ServiceName::new(topics::ARBITRATION).map_err(ipc("service name", topics::ARBITRATION))
}

pub(crate) fn open_board_reader<S: IoxService>(
    node: &Node<S>,
    prefix: &str,
) -> Result<Reader<S, u32>> {
    let board = node
        .service_builder(&board_name()?)
        .blackboard_opener::<u32>()
        .max_readers(limits::MAX_BOARD_READERS)
        .max_nodes(limits::MAX_NODES)
        .open()
        .map_err(|e| {
            Error::Ipc(format!(
                "no arbitration board `{}` in the launch prefix `{prefix}` ({e:?}): is its \
                 launcher running? Components join a running launch; start one with `twip launch`",
                topics::ARBITRATION
            ))
        })?;
    board
        .reader_builder()
        .create()
        .map_err(ipc("creating a reader of", topics::ARBITRATION))
}

/// The writing side of the arbitration board: only the launcher (and tests) hold one.
pub struct BoardWriter<S: IoxService> {
    pub(crate) _writer: Writer<S, u32>,
    pub(crate) entries: Vec<(u32, EntryHandleMut<S, u32, ActiveSource>)>,
    pub(crate) values: Vec<(u32, ActiveSource)>,
    pub(crate) notifier: Notifier<S>,
    pub(crate) _factory: iceoryx2::service::port_factory::blackboard::PortFactory<S, u32>,
}

impl<S: IoxService> BoardWriter<S> {
    /// Creates the board with every arbitrated topic's initial source (`initial(topic id)`) and
    /// the lockstep gate open through `gate`.
    pub fn create(
        node: &Node<S>,
        initial: impl Fn(u32) -> ActiveSource,
        gate: u64,
    ) -> Result<Self> {
        let mut creator = node
            .service_builder(&board_name()?)
            .blackboard_creator::<u32>()
            .max_readers(limits::MAX_BOARD_READERS)
            .max_nodes(limits::MAX_NODES);
        let mut values = vec![];
        for id in graph::arbitrated_topics() {
            let v = initial(id);
            creator = creator.add::<ActiveSource>(id, v);
            values.push((id, v));
        }
        let g = ActiveSource {
            switch_cycle: gate,
            ..Default::default()
        };
        creator = creator.add::<ActiveSource>(GATE_KEY, g);
        values.push((GATE_KEY, g));
        let factory = creator
            .create()
            .map_err(ipc("creating the arbitration board", topics::ARBITRATION))?;
        let writer = factory
            .writer_builder()
            .create()
            .map_err(ipc("creating the writer of", topics::ARBITRATION))?;
        let mut entries = vec![];
        for (id, _) in &values {
            entries.push((
                *id,
                writer
                    .entry::<ActiveSource>(id)
                    .map_err(ipc("opening the board entry", &id.to_string()))?,
            ));
        }
        let notifier = open_event(node, topics::ARBITRATION)?
            .notifier_builder()
            .create()
            .map_err(ipc("creating notifier", topics::ARBITRATION))?;
        Ok(BoardWriter {
            _writer: writer,
            entries,
            values,
            notifier,
            _factory: factory,
        })
    }

    /// Writes a key's value (its generation is counted here) and notifies the board's event.
    /// A topic's party that the new value drops becomes its `retired` one, so that its
    /// samples still on the way are not taken for an intruder's.
    pub fn set(&mut self, key: u32, mut value: ActiveSource) {
        let Some(i) = self.values.iter().position(|(k, _)| *k == key) else {
            tracing::error!("arbitration board has no key {key}");
            return;
        };
        let old = self.values[i].1;
        if key != GATE_KEY && value.retired == 0 {
            let parties = [value.before, value.after];
            value.retired = [old.before, old.after, old.retired]
                .into_iter()
                .find(|s| *s != 0 && !parties.contains(s))
                .unwrap_or(0);
        }
        value.generation = old.generation + 1;
        self.values[i].1 = value;
        self.entries[i].1.update_with_copy(value);
        let _ = self.notifier.notify();
    }

    pub fn get(&self, key: u32) -> ActiveSource {
        self.values
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, v)| *v)
            .unwrap_or_default()
    }
}
