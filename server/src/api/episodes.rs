//! Episode calls: a worker's upload, and a task's episodes listed or read
//! one at a time.

use super::Api;
use crate::error::ApiError;
use crate::types::{Episode, EpisodePage, EpisodeRecord, ListEpisodes, UploadEpisode};

impl Api {
    /// Stores an episode (`switchpush episode --json` output) of the lease's
    /// task at its index ([`crate::episodes::new_episode`] checks it; the
    /// store checks the lease again in the transaction that stores it).
    pub async fn upload_episode(&self, lease_id: &str, up: &UploadEpisode) -> Result<EpisodeRecord, ApiError> {
        let task = self.store.lease_task(lease_id).await?;
        let new = crate::episodes::new_episode(&task, up)?;
        Ok(self.store.insert_episode(lease_id, &new).await?)
    }

    /// One page of a task's episodes, without trajectories and rounds.
    pub async fn list_episodes(&self, req: &ListEpisodes) -> Result<EpisodePage, ApiError> {
        if req.task_id.is_empty() {
            return Err(ApiError::invalid("task_id", "required"));
        }
        let (records, next_page_token) = self
            .store
            .list_episodes(&req.task_id, req.page_size, &req.page_token)
            .await?;
        let episodes = records
            .iter()
            .map(crate::episodes::episode_out)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(EpisodePage {
            episodes,
            next_page_token,
        })
    }

    /// One episode with its rounds and trajectory.
    pub async fn get_episode(&self, id: &str) -> Result<Episode, ApiError> {
        if id.is_empty() {
            return Err(ApiError::invalid("id", "required"));
        }
        crate::episodes::episode_out(&self.store.episode(id).await?)
    }
}
