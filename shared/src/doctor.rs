//! The self-check report both binaries print (`vibe-edge doctor`, `vibe-train doctor`): one line
//! per native part, each check's failure caught as a failed line.

/// One line of a self-check report.
#[derive(Debug, Clone)]
pub struct Check {
    pub name: &'static str,
    pub ok: bool,
    pub detail: String,
}

impl Check {
    /// Runs one check; an error becomes a failed line with its whole context chain.
    pub fn run(
        name: &'static str,
        f: impl FnOnce() -> Result<String, Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        match f() {
            Ok(detail) => Check { name, ok: true, detail },
            Err(e) => {
                let mut detail = e.to_string();
                let mut source = e.source();
                while let Some(s) = source {
                    detail.push_str(": ");
                    detail.push_str(&s.to_string());
                    source = s.source();
                }
                Check { name, ok: false, detail }
            }
        }
    }

    /// The line as printed: `ok   name  detail` or `FAIL name  detail`.
    pub fn line(&self) -> String {
        format!("{:<4} {:<16} {}", if self.ok { "ok" } else { "FAIL" }, self.name, self.detail)
    }
}

/// Prints every line to stdout and says whether all checks passed (an error when stdout cannot
/// be written).
pub fn print_report(checks: &[Check]) -> Result<bool, crate::output::StdoutError> {
    for c in checks {
        crate::outln!("{}", c.line())?;
    }
    Ok(checks.iter().all(|c| c.ok))
}
