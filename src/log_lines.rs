//! Progress without a terminal: a hidden progress bar (logs, array jobs, `nohup`) becomes a
//! line every tenth of the work.

use std::io::IsTerminal;

/// Whether stderr is not a terminal, so that progress bars are hidden and lines printed.
pub fn wanted() -> bool {
    !std::io::stderr().is_terminal()
}

/// Whether `done` of `total` has just crossed a tenth (or finished): the moment for a line.
pub fn crosses_tenth(done: usize, total: usize) -> bool {
    let total = total.max(1);
    done == total || (done > 0 && done * 10 / total != (done - 1) * 10 / total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_at_each_tenth_and_at_the_end() {
        let at: Vec<usize> = (1..=25).filter(|&d| crosses_tenth(d, 25)).collect();
        assert_eq!(at, [3, 5, 8, 10, 13, 15, 18, 20, 23, 25]);
        assert!(crosses_tenth(1, 1));
        assert!(!crosses_tenth(0, 10));
    }
}
