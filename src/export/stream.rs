//! Writers fed a response chunk by chunk, so that a run's files are written
//! as it is computed and memory does not grow with its duration (the bytes
//! are those the whole-response writers wrote before; `run`'s golden
//! outputs were compared).

use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use super::{csv_header, csv_io, err, json_io, temp_in, ExportError};
use crate::sim::Response;

/// A file of a batch being written: a temporary file beside its target,
/// renamed only when the whole batch commits (see [`super::Batch`]).
pub struct Staging {
    file: BufWriter<File>,
    tmp: tempfile::TempPath,
    target: PathBuf,
    /// Bytes handed to the file so far, and how many of them the kernel
    /// has been asked to start writing back ([`WRITEBACK_STEP`]).
    written: u64,
    kicked: u64,
}

/// Bytes of a staged file after which its write-back to disk is started
/// while the rest is still being computed, so that the sync that ends the
/// file (before it is renamed into place) waits for the last stretch only.
/// On the default `run`, the sync of 11 MB had both cores idle for about
/// 3 ms at its end.
const WRITEBACK_STEP: u64 = 1 << 20;

/// Bytes buffered before a staged file is written to.
const STAGING_BUFFER: usize = 1 << 18;

impl Staging {
    /// A new temporary file beside `target`.
    pub fn new(target: &Path) -> Result<Staging, ExportError> {
        let (file, tmp) = temp_in(super::parent_dir(target), ".tmp")
            .map_err(|e| err(target, e))?
            .into_parts();
        Ok(Staging {
            file: BufWriter::with_capacity(STAGING_BUFFER, file),
            tmp,
            target: target.to_path_buf(),
            written: 0,
            kicked: 0,
        })
    }

    /// Asks the kernel to start writing back what has been written since
    /// the last time (Linux; advice only, so its failure is ignored: the
    /// sync in [`Staging::close`] is what guarantees the data).
    fn start_writeback(&mut self) {
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            if self.file.flush().is_err() {
                return;
            }
            let (from, to) = (self.kicked, self.written);
            // SAFETY: the descriptor is this file's, open for the
            // duration of the call; the call only reads its arguments.
            unsafe {
                libc::sync_file_range(
                    self.file.get_ref().as_raw_fd(),
                    from as libc::off64_t,
                    (to - from) as libc::off64_t,
                    libc::SYNC_FILE_RANGE_WRITE,
                );
            }
        }
        self.kicked = self.written;
    }

    /// A second handle on the same file, for a writer that consumes its
    /// output (the NPY writer); what it writes is checked by [`Staging::close_sized`].
    pub fn shared(&self) -> std::io::Result<BufWriter<File>> {
        Ok(BufWriter::with_capacity(
            1 << 16,
            self.file.get_ref().try_clone()?,
        ))
    }

    /// As [`Staging::close`], after checking that the file holds at least
    /// `bytes` bytes (a writer that flushed on drop could not report).
    pub fn close_sized(self, bytes: u64) -> Result<(tempfile::TempPath, PathBuf), ExportError> {
        let (tmp, target) = self.close()?;
        let len = std::fs::metadata(&tmp).map_err(|e| err(&target, e))?.len();
        if len < bytes {
            return Err(err(
                &target,
                format!("short write: {len} of at least {bytes} bytes"),
            ));
        }
        Ok((tmp, target))
    }

    /// Flushed and synced: `(temporary path, target)` for
    /// [`super::Batch::stage_written`].
    pub fn close(mut self) -> Result<(tempfile::TempPath, PathBuf), ExportError> {
        self.file.flush().map_err(|e| err(&self.target, e))?;
        self.file.get_ref().sync_all().map_err(|e| err(&self.target, e))?;
        Ok((self.tmp, self.target))
    }
}

impl Write for Staging {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.written += n as u64;
        if self.written - self.kicked >= WRITEBACK_STEP {
            self.start_writeback();
        }
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

/// CSV rows as the chunks come, the header first.
pub struct CsvStream<W: Write> {
    w: csv::Writer<W>,
    row: Vec<f64>,
    record: csv::ByteRecord,
}

impl<W: Write> CsvStream<W> {
    /// Writes the header of responses shaped like `like`.
    pub fn new(out: W, like: &Response) -> std::io::Result<Self> {
        // Numbers and column names never need quotes: skip the check.
        // A buffer as large as the staged file's, so that its blocks pass
        // through that one uncopied (a `BufWriter` hands on whole any write
        // at least its own size).
        let mut w = csv::WriterBuilder::new()
            .quote_style(csv::QuoteStyle::Never)
            .buffer_capacity(STAGING_BUFFER)
            .from_writer(out);
        w.write_record(csv_header(like)).map_err(csv_io)?;
        Ok(CsvStream {
            w,
            row: Vec::new(),
            record: csv::ByteRecord::new(),
        })
    }

    /// Appends the rows of `r`.
    pub fn push(&mut self, r: &Response) -> std::io::Result<()> {
        self.push_from(r, 0)
    }

    /// Appends the rows of `r` from row `start` on.
    pub fn push_from(&mut self, r: &Response, start: usize) -> std::io::Result<()> {
        // Each number as serde's `serialize` of the row would write it
        // (the shortest form that reads back to the same bits; zmij writes
        // the bytes ryu, which csv uses, does, about twice as fast),
        // without serde's per-field dispatch. A row goes in as one byte
        // record: the csv writer copies a record that fits its buffer in
        // one pass, past its per-field state machine (2-5 % of
        // `cargo bench --bench export`).
        let mut text = zmij::Buffer::new();
        for k in start..r.len() {
            self.row.clear();
            self.row.push(r.time[k]);
            self.row.extend(r.columns.iter().map(|c| c[k]));
            self.row.push(r.energy[k]);
            self.record.clear();
            for v in &self.row {
                self.record.push_field(text.format(*v).as_bytes());
            }
            self.w.write_byte_record(&self.record).map_err(csv_io)?;
        }
        Ok(())
    }

    /// The writer, flushed.
    pub fn finish(self) -> std::io::Result<W> {
        self.w.into_inner().map_err(csv::IntoInnerError::into_error)
    }
}

/// An NPY array of a known number of samples, rows as the chunks come.
pub struct NpyStream<W: Write> {
    w: npyz::NpyWriter<f64, W>,
}

impl<W: Write> NpyStream<W> {
    /// The header of `samples` rows of the columns of `like`.
    pub fn new(out: W, like: &Response, samples: usize) -> std::io::Result<Self> {
        use npyz::WriterBuilder;
        let cols = like.columns.len() + 2;
        let w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[samples as u64, cols as u64])
            .writer(out)
            .begin_nd()?;
        Ok(NpyStream { w })
    }

    /// Appends the rows of `r`.
    pub fn push(&mut self, r: &Response) -> std::io::Result<()> {
        for k in 0..r.len() {
            self.w.push(&r.time[k])?;
            for c in &r.columns {
                self.w.push(&c[k])?;
            }
            self.w.push(&r.energy[k])?;
        }
        Ok(())
    }

    /// Checks the row count and ends the array.
    pub fn finish(self) -> std::io::Result<()> {
        self.w.finish()
    }
}

/// `{"t": [...], "theta1": [...], ..., "energy": [...]}` of a run too long
/// to hold: each column goes to its own anonymous temporary file beside
/// the target (nothing of it is visible, or left, in the folder), and the
/// document is put together at the end.
pub struct JsonStream {
    names: Vec<String>,
    columns: Vec<BufWriter<File>>,
    empty: bool,
}

impl JsonStream {
    /// Column files for responses shaped like `like`, in `dir`.
    pub fn new(dir: &Path, like: &Response) -> std::io::Result<Self> {
        let mut names = vec!["t".to_string()];
        names.extend(like.names.iter().cloned());
        names.push("energy".into());
        let columns = names
            .iter()
            .map(|_| tempfile::tempfile_in(dir).map(|f| BufWriter::with_capacity(1 << 15, f)))
            .collect::<std::io::Result<_>>()?;
        Ok(JsonStream {
            names,
            columns,
            empty: true,
        })
    }

    /// Appends the samples of `r`.
    pub fn push(&mut self, r: &Response) -> std::io::Result<()> {
        let sources = std::iter::once(&r.time)
            .chain(&r.columns)
            .chain(std::iter::once(&r.energy));
        for (out, values) in self.columns.iter_mut().zip(sources) {
            for (i, v) in values.iter().enumerate() {
                out.write_all(if self.empty && i == 0 { b"[" } else { b"," })?;
                serde_json::to_writer(&mut *out, v).map_err(json_io)?;
            }
        }
        if !r.is_empty() {
            self.empty = false;
        }
        Ok(())
    }

    /// The document, into `out`.
    pub fn finish(self, out: &mut impl Write) -> std::io::Result<()> {
        out.write_all(b"{")?;
        for (i, (name, column)) in self.names.iter().zip(self.columns).enumerate() {
            if i > 0 {
                out.write_all(b",")?;
            }
            serde_json::to_writer(&mut *out, name).map_err(json_io)?;
            out.write_all(b":")?;
            let mut file = column.into_inner().map_err(std::io::IntoInnerError::into_error)?;
            file.rewind()?;
            std::io::copy(&mut file, out)?;
            out.write_all(if self.empty { b"[]" } else { b"]" })?;
        }
        out.write_all(b"}\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A staged file several write-back steps long, written in odd-sized
    /// pieces, holds exactly what was written once closed, and only at
    /// its temporary path until the batch renames it.
    #[test]
    fn a_long_staged_file_holds_every_byte() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("long.csv");
        let bytes: Vec<u8> = (0..(3 * WRITEBACK_STEP as usize + 12_345))
            .map(|i| (i % 251) as u8)
            .collect();
        let mut staging = Staging::new(&target).unwrap();
        for piece in bytes.chunks(70_001) {
            staging.write_all(piece).unwrap();
        }
        assert!(
            staging.kicked >= 3 * WRITEBACK_STEP,
            "write-back started {} bytes in",
            staging.kicked
        );
        let (tmp, named) = staging.close().unwrap();
        assert_eq!(named, target);
        assert!(!target.exists());
        assert_eq!(std::fs::read(&tmp).unwrap(), bytes);
    }
}
