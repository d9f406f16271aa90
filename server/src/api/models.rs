//! Model calls: resolving a version by id or alias, reading, listing and
//! aliasing versions, the cache of loaded policies, and a training task's
//! model upload.

use super::{Api, lock};
use crate::error::{ApiError, echo};
use crate::store::StoreError;
use crate::types::{Method, ModelList, ModelVersion, NewModelVersion};
use std::sync::Arc;
use switchpush_core::Object;
use switchpush_core::learn::ddpg::DdpgModelFile;
use switchpush_core::learn::{ModelFile, QPolicy};
use tonic::Code;

impl Api {
    /// A model given by id or by an alias of `object`.
    pub(super) async fn resolve_model(&self, field: &str, object: &str, model: &str) -> Result<ModelVersion, ApiError> {
        match self.store.model_version(model).await {
            Ok(m) if m.object == object => return Ok(m),
            Ok(m) => {
                return Err(ApiError::invalid(
                    field,
                    format!(
                        "model version {} is for object {}, not {}",
                        echo(model),
                        echo(&m.object),
                        echo(object)
                    ),
                ));
            }
            Err(StoreError::NotFound { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        match self.store.model_by_alias(object, model).await {
            Ok(m) => Ok(m),
            Err(StoreError::NotFound { .. }) => Err(ApiError::not_found(
                field,
                format!("no model version or alias {} of object {}", echo(model), echo(object)),
            )),
            Err(e) => Err(e.into()),
        }
    }

    pub async fn list_models(&self, object: &str) -> Result<ModelList, ApiError> {
        let object = if object.is_empty() { None } else { Some(object) };
        Ok(ModelList {
            models: self.store.list_models(object).await?,
        })
    }

    /// By id, or (id empty) by object and alias.
    pub async fn get_model(&self, id: &str, object: &str, alias: &str) -> Result<ModelVersion, ApiError> {
        if !id.is_empty() {
            return Ok(self.store.model_version(id).await?);
        }
        if object.is_empty() {
            return Err(ApiError::invalid("id", "required (or give object and alias)"));
        }
        if alias.is_empty() {
            return Err(ApiError::invalid("alias", "required with object when id is empty"));
        }
        Ok(self.store.model_by_alias(object, alias).await?)
    }

    /// The model file bytes and its version.
    pub async fn model_weights(
        &self,
        id: &str,
        object: &str,
        alias: &str,
    ) -> Result<(ModelVersion, Vec<u8>), ApiError> {
        let m = self.get_model(id, object, alias).await?;
        let bytes = self.store.model_weights(&m.id).await?;
        Ok((m, bytes))
    }

    pub async fn set_alias(&self, id: &str, alias: &str) -> Result<ModelVersion, ApiError> {
        if id.is_empty() {
            return Err(ApiError::invalid("id", "required"));
        }
        Ok(self.store.set_alias(id, alias).await?)
    }

    pub(super) async fn policy(&self, model: &ModelVersion, object: &Object) -> Result<Arc<QPolicy>, ApiError> {
        if let Some(p) = lock(&self.policies).get(&model.id) {
            return Ok(p.clone());
        }
        let bytes = self.store.model_weights(&model.id).await?;
        let text = std::str::from_utf8(&bytes).map_err(|_| {
            ApiError::failed_precondition("model", format!("model version {} is not a model file", model.id))
        })?;
        if DdpgModelFile::is_one(text) {
            return Err(ApiError::failed_precondition(
                "model",
                format!(
                    "model version {} is a DDPG-HER model: it moves the pusher directly and chooses no push \
                     point, so it cannot plan one; give an SP-MPC or SP-PP model",
                    model.id
                ),
            ));
        }
        let file = ModelFile::parse(text, "model")
            .map_err(|e| ApiError::failed_precondition("model", format!("model version {}: {e}", model.id)))?;
        let policy = QPolicy::from_model(file, object)
            .map_err(|e| ApiError::failed_precondition("model", format!("model version {}: {e}", model.id)))?;
        let policy = Arc::new(policy);
        lock(&self.policies).insert(model.id.clone(), policy.clone());
        Ok(policy)
    }

    /// Stores a model file uploaded by a training task's worker.
    pub async fn upload_model(&self, lease_id: &str, data: &[u8], parent_id: &str) -> Result<ModelVersion, ApiError> {
        let task = self.store.lease_task(lease_id).await?;
        let Some(train) = &task.train else {
            return Err(ApiError::failed_precondition(
                "lease_id",
                format!(
                    "task {} is not a training task; only training tasks upload models",
                    task.id
                ),
            ));
        };
        let text = std::str::from_utf8(data).map_err(|_| {
            ApiError::invalid(
                "data",
                "not UTF-8 text; expected a model file as `switchpush train` writes it",
            )
        })?;
        let entry = self.object_at(&train.object, train.object_version).await?;
        let check_object = |meta: &switchpush_core::learn::ObjectMeta| {
            meta.check(&entry.1)
                .map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "data.", &e.to_string()))
        };
        let (method, seed, hyperparameters, metrics) = if DdpgModelFile::is_one(text) {
            let file = DdpgModelFile::parse(text, "data")
                .map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e.to_string()))?;
            check_object(&file.object)?;
            let hyperparameters = serde_json::json!({
                "config": file.config,
                "exec": file.exec,
                "actor": file.actor,
            });
            let metrics = serde_json::to_string(&file.metrics).map_err(ApiError::internal)?;
            (Method::DdpgHer, file.seed, hyperparameters, metrics)
        } else {
            let file = ModelFile::parse(text, "data")
                .map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e.to_string()))?;
            check_object(&file.object)?;
            let method = match file.method {
                switchpush_core::executor::Method::SpMpc => Method::SpMpc,
                switchpush_core::executor::Method::SpPp => Method::SpPp,
            };
            let hyperparameters = serde_json::json!({
                "config": file.config,
                "exec": file.exec,
                "network": file.network,
            });
            let metrics = serde_json::to_string(&file.metrics).map_err(ApiError::internal)?;
            (method, file.seed, hyperparameters, metrics)
        };
        if (method == Method::DdpgHer) != (train.method == Method::DdpgHer) {
            return Err(ApiError::invalid(
                "data",
                format!(
                    "a {} model file for a {} training task",
                    method.as_db(),
                    train.method.as_db()
                ),
            ));
        }
        let parent = if !parent_id.is_empty() {
            Some(parent_id.to_string())
        } else if !train.parent_model.is_empty() {
            Some(train.parent_model.clone())
        } else {
            None
        };
        let new = NewModelVersion {
            object: train.object.clone(),
            object_version: train.object_version,
            method,
            seed,
            hyperparameters_json: hyperparameters.to_string(),
            metrics_json: metrics,
            parent_id: parent,
            weights: data.to_vec(),
            expected_sha256: None,
            task_id: Some(task.id.clone()),
            lease_id: Some(lease_id.to_string()),
        };
        let m = self.store.insert_model_version(&new).await?;
        tracing::info!(task = %task.id, model = %m.id, "model version stored");
        Ok(m)
    }
}
