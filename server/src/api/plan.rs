//! The Plan call: an object version and (given) a model's policy, planned
//! off the async runtime by [`crate::plan`].

use super::Api;
use crate::error::{ApiError, echo};
use crate::plan;
use crate::store::StoreError;
use crate::types::{PlanRequest, PlanResponse};

impl Api {
    pub async fn plan(&self, req: &PlanRequest) -> Result<PlanResponse, ApiError> {
        if req.object.is_empty() {
            return Err(ApiError::invalid("object", "required"));
        }
        let entry = match self.object_at(&req.object, req.object_version).await {
            Ok(o) => o,
            Err(StoreError::NotFound { field: "name", .. }) => {
                return Err(ApiError::not_found(
                    "object",
                    format!("unknown object {}", echo(&req.object)),
                ));
            }
            Err(StoreError::NotFound { .. }) => {
                return Err(ApiError::not_found(
                    "object_version",
                    format!("object {} has no version {}", echo(&req.object), req.object_version),
                ));
            }
            Err(e) => return Err(e.into()),
        };
        let policy = if req.model.is_empty() || req.push_point != 0 {
            None
        } else {
            let m = self.resolve_model("model", &req.object, &req.model).await?;
            Some(self.policy(&m, &entry.1).await?)
        };
        let (pose, goal, pp) = (req.pose, req.goal, req.push_point);
        tokio::task::spawn_blocking(move || plan::plan(&entry.1, pose, goal, pp, policy.as_deref()))
            .await
            .map_err(|e| ApiError::internal(format!("plan: {e}")))?
    }
}
