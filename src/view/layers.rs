//! The viewer's translucent labels: on a GPU, the renderer casts and blends them itself
//! (passes 3 and 4, `GpuRenderer::draw_translucent`); on a CPU device (lavapipe), or when asked,
//! each finished frame of the opaque labels (or the background
//! when every visible label is translucent) is read back and the translucent layers are
//! composited over it on the CPU (`cpu::composite`), on a thread of its own so that the window
//! stays responsive; the composited image goes to the display through a host-visible buffer.
//! The layers' opacity and colours are set from the panel's state when a frame starts, so
//! changing them needs no preprocessing.

use crate::cpu::composite::{composite_while, Translucency};
use crate::gpu::buffer::Buffer;
use crate::gpu::GpuContext;
use crate::render::{Frame, RenderSettings};
use crate::scene::LabelOpacity;
use anyhow::{anyhow, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, TryRecvError};
use std::sync::Arc;
use std::time::Instant;

/// Where the viewer's translucent labels are cast and blended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LayersOn {
    /// The GPU's passes on a GPU; the CPU compositor on a CPU device, where a camera move
    /// can stop a composite part way (a dispatch cannot be stopped).
    #[default]
    Auto,
    Gpu,
    Cpu,
}

impl LayersOn {
    /// Whether the renderer on `ctx` draws the layers.
    pub fn gpu(self, ctx: &GpuContext) -> bool {
        match self {
            LayersOn::Auto => ctx.info.kind != vk::PhysicalDeviceType::CPU,
            LayersOn::Gpu => true,
            LayersOn::Cpu => false,
        }
    }
}

/// Where the frame being composited is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Polled {
    /// None is being composited.
    Idle,
    Running,
    /// Composited in `ms` milliseconds: its image is ready to upload.
    Done {
        ms: f64,
    },
    /// Stopped before the end: nothing to show.
    Stopped,
}

/// A frame composited on the compositing thread, with the layers it borrowed.
struct Composited {
    translucency: Box<Translucency>,
    frame: Frame,
    ms: f64,
    /// Every row was composited (not stopped by [`ViewLayers::stop`]).
    whole: bool,
}

pub struct ViewLayers {
    ctx: Arc<GpuContext>,
    /// The layers; `None` while the compositing thread holds them.
    translucency: Option<Box<Translucency>>,
    job: Option<Receiver<Composited>>,
    /// Set to stop the frame being composited.
    stop: Arc<AtomicBool>,
    /// Set by the compositing thread when its frame is done (to be collected by `poll`).
    done: Arc<AtomicBool>,
    count: usize,
    /// The last composited image, until it is copied into the upload buffer.
    finished: Option<Frame>,
    upload: Option<Buffer>,
}

impl ViewLayers {
    pub fn new(ctx: Arc<GpuContext>, translucency: Box<Translucency>) -> ViewLayers {
        ViewLayers {
            ctx,
            count: translucency.layers.len(),
            translucency: Some(translucency),
            job: None,
            stop: Arc::new(AtomicBool::new(false)),
            done: Arc::new(AtomicBool::new(false)),
            finished: None,
            upload: None,
        }
    }

    /// Composite these layers from now on (a composite under way is stopped and dropped).
    pub fn replace(&mut self, translucency: Box<Translucency>) {
        self.stop();
        self.job = None;
        self.finished = None;
        self.count = translucency.layers.len();
        self.translucency = Some(translucency);
    }

    /// A frame is being composited (or is done and not yet collected).
    pub fn busy(&self) -> bool {
        self.job.is_some()
    }

    /// The frame being composited is done: [`ViewLayers::poll`] collects it at once.
    pub fn ready(&self) -> bool {
        self.job.is_some() && self.done.load(Ordering::Acquire)
    }

    /// How many translucent labels have a layer.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Start compositing the layers over `frame` (drawn with `s`), each with its opacity in
    /// `opacity` and its colour in `colours` (per palette index).
    pub fn start(
        &mut self,
        mut frame: Frame,
        s: &RenderSettings,
        opacity: &LabelOpacity,
        colours: &[[f64; 3]],
    ) -> Result<()> {
        let mut translucency = self
            .translucency
            .take()
            .ok_or_else(|| anyhow!("the layers are already compositing a frame"))?;
        for l in &mut translucency.layers {
            let label = &mut l.layer.label;
            label.opacity = opacity.of(label.value);
            if let Some(&c) = colours.get(label.index as usize) {
                label.colour = c;
            }
        }
        let (sender, receiver) = channel();
        let s = s.clone();
        self.stop = Arc::new(AtomicBool::new(false));
        self.done = Arc::new(AtomicBool::new(false));
        let stop = self.stop.clone();
        let done = self.done.clone();
        std::thread::spawn(move || {
            let t = Instant::now();
            let whole = composite_while(&mut frame, &translucency, &s, &|| {
                !stop.load(Ordering::Relaxed)
            });
            let ms = t.elapsed().as_secs_f64() * 1e3;
            // The viewer may have moved on (new layers, closed): nothing to do then.
            let _ = sender.send(Composited {
                translucency,
                frame,
                ms,
                whole,
            });
            done.store(true, Ordering::Release);
        });
        self.job = Some(receiver);
        self.finished = None;
        Ok(())
    }

    /// Stop the frame being composited (a newer one is wanted): [`ViewLayers::poll`] then
    /// gives it back soon, as not composited.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Collect a composited frame if one is done (`wait`: block for it): its compositing time
    /// in milliseconds, or [`Polled::Stopped`] when it was stopped (nothing to show).
    pub fn poll(&mut self, wait: bool) -> Result<Polled> {
        let Some(job) = &self.job else {
            return Ok(Polled::Idle);
        };
        let done = if wait {
            job.recv()
                .map_err(|_| anyhow!("the compositing thread failed"))?
        } else {
            match job.try_recv() {
                Ok(d) => d,
                Err(TryRecvError::Empty) => return Ok(Polled::Running),
                Err(TryRecvError::Disconnected) => {
                    return Err(anyhow!("the compositing thread failed"))
                }
            }
        };
        self.job = None;
        self.translucency = Some(done.translucency);
        if !done.whole {
            return Ok(Polled::Stopped);
        }
        self.finished = Some(done.frame);
        Ok(Polled::Done { ms: done.ms })
    }

    /// Copy the composited image into the upload buffer and give it (with its width and
    /// height), once per composited frame. Call only when no copy from the buffer is pending on
    /// the device (after the window's previous frame finished).
    pub fn upload_source(&mut self) -> Result<Option<(vk::Buffer, usize, usize)>> {
        let Some(frame) = self.finished.take() else {
            return Ok(None);
        };
        let bytes: &[u8] = bytemuck::cast_slice(&frame.rgba);
        if self
            .upload
            .as_ref()
            .is_none_or(|b| b.size < bytes.len() as u64)
        {
            if let Some(mut old) = self.upload.take() {
                // SAFETY: wait for any copy from the old buffer before destroying it.
                unsafe { self.ctx.device.device_wait_idle() }?;
                old.destroy(&self.ctx);
            }
            self.upload = Some(Buffer::new(
                &self.ctx,
                "composited frame",
                bytes.len() as u64,
                vk::BufferUsageFlags::TRANSFER_SRC,
                MemoryLocation::CpuToGpu,
            )?);
        }
        let buffer = self
            .upload
            .as_mut()
            .ok_or_else(|| anyhow!("upload buffer"))?;
        buffer.write(bytes)?;
        Ok(Some((buffer.raw, frame.width, frame.height)))
    }
}

impl Drop for ViewLayers {
    fn drop(&mut self) {
        // A composite under way has no one to give its frame to.
        self.stop();
        if let Some(mut b) = self.upload.take() {
            // SAFETY: nothing may read the buffer once the device is idle.
            unsafe {
                let _ = self.ctx.device.device_wait_idle();
            }
            b.destroy(&self.ctx);
        }
    }
}
