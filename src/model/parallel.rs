//! Data-parallel loops of the CPU kernels (conv3, group_norm, strided) and of the scan's
//! resampling: over rayon's threads natively, in order on one thread in wasm32, where rayon
//! does not run.

/// `f(index, chunk)` over `data` split into chunks of `len`.
pub(crate) fn for_each_chunk<T: Send>(
    data: &mut [T],
    len: usize,
    f: impl Fn(usize, &mut [T]) + Sync + Send,
) {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        data.par_chunks_mut(len)
            .enumerate()
            .for_each(|(i, chunk)| f(i, chunk));
    }
    #[cfg(target_arch = "wasm32")]
    data.chunks_mut(len)
        .enumerate()
        .for_each(|(i, chunk)| f(i, chunk));
}

/// `f(i)` for `i` in `0..count`.
pub(crate) fn for_each_index(count: usize, f: impl Fn(usize) + Sync + Send) {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        (0..count).into_par_iter().for_each(f);
    }
    #[cfg(target_arch = "wasm32")]
    (0..count).for_each(f);
}
