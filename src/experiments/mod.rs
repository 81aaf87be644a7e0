//! The paper's experiments (section 5) as commands that write reports a person can read (Markdown,
//! PNG figures, JSON): [`simulate`] (Algorithm 2, Table 5, Figure 11), [`practical`] (`evaluate`:
//! Algorithm 3, Tables 4 and 6, eq. 30, Figure 12; `compare`: Table 7, Figure 13) with the image-only
//! [`baselines`]. Each writes into a folder checked by [`report_dir`].

pub mod baselines;
pub mod plot;
pub mod practical;
pub mod report_dir;
pub mod simulate;
