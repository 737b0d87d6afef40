//! The migrations of `migrations/comms-trainer/`, embedded in the binary and applied by
//! [`dyad_kit::sqlite::open`].

/// The migrations of `migrations/comms-trainer/`, in version order. The test below keeps
/// this list in step with the files.
pub(super) const MIGRATIONS: dyad_kit::sqlite::Migrations = &[
    (
        1,
        "init",
        include_str!("../../../../migrations/comms-trainer/0001_init.sql"),
    ),
    (
        2,
        "workers",
        include_str!("../../../../migrations/comms-trainer/0002_workers.sql"),
    ),
];

#[cfg(test)]
mod tests {
    #[test]
    fn embedded_migrations_match_the_directory() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations/comms-trainer");
        dyad_kit::sqlite::check_directory(&dir, super::MIGRATIONS).unwrap();
    }
}
