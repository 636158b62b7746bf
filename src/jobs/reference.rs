//! The reference a job's holder stores with the job, for every replica that runs one of its k values.

use serde::{Deserialize, Serialize};

use crate::domain::solve::ReferenceResult;
use crate::store::model::JobRecord;

/// The reference f1⁰, f2⁰ of a job (docs/method.md §6) as its holder computed it, kept with the job as it
/// opens the k values: every replica that runs one of them normalises with these numbers, whatever its
/// build or its CPU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredReference {
    pub reference: ReferenceResult,
    /// The build that computed it (`taskplace` and its version).
    pub made_by: String,
}

impl StoredReference {
    pub fn new(reference: ReferenceResult) -> StoredReference {
        StoredReference {
            reference,
            made_by: concat!("taskplace ", env!("CARGO_PKG_VERSION")).to_string(),
        }
    }

    /// The job's stored reference, if it has one; an error names a document that is not one.
    pub fn of(job: &JobRecord) -> Result<Option<StoredReference>, String> {
        job.reference
            .clone()
            .map(|v| serde_json::from_value(v).map_err(|e| format!("the stored reference of job `{}`: {e}", job.id)))
            .transpose()
    }
}
