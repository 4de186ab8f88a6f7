// Diagnoses headless Chromium's WebGPU on this machine, without printmesh: two GPUDevices, one
// presents three frames to a canvas, then the other maps a buffer (what a compute readback
// does). Prints whether the devices survive and whether the canvas shows in a screenshot.
//
//   node tests/browser/webgpu-present-probe.mjs                      (--enable-unsafe-webgpu only)
//   node tests/browser/webgpu-present-probe.mjs --use-angle=swiftshader --enable-features=Vulkan --use-vulkan=swiftshader
//
// On Chromium 156 (Debian) with SwiftShader the first form loses both devices ("Device was
// destroyed"; mapAsync: "A valid external Instance reference no longer exists.") and the canvas
// is blank; the second form (what e2e.mjs adds in its webgpu mode) keeps them and shows red.
import { chromium } from 'playwright-core';
import { createServer } from 'node:http';

const PAGE = '<!doctype html><body style="margin:0;background:#fff"><canvas id="c" width="64" height="64" style="width:64px;height:64px"></canvas></body>';
const server = createServer((_, res) => res.writeHead(200, { 'Content-Type': 'text/html' }).end(PAGE));
await new Promise((ok) => server.listen(0, '127.0.0.1', ok));
const browser = await chromium.launch({
  executablePath: '/usr/bin/chromium',
  args: ['--headless=new', '--no-sandbox', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync', '--disable-quic', '--enable-unsafe-webgpu', ...process.argv.slice(2)],
});
try {
  const page = await browser.newPage();
  await page.goto(`http://127.0.0.1:${server.address().port}/`);
  const log = await page.evaluate(async () => {
    const log = [];
    if (!navigator.gpu) return ['no navigator.gpu'];
    const device = async (name) => {
      const a = await navigator.gpu.requestAdapter();
      if (!a) throw new Error('no adapter');
      const d = await a.requestDevice();
      d.lost.then((i) => log.push(`device ${name} lost: ${i.reason} "${i.message}"`));
      return d;
    };
    const compute = await device('compute');
    const view = await device('view');
    const ctx = document.getElementById('c').getContext('webgpu');
    ctx.configure({ device: view, format: navigator.gpu.getPreferredCanvasFormat(), alphaMode: 'opaque' });
    for (let f = 0; f < 3; f++) {
      const enc = view.createCommandEncoder();
      enc.beginRenderPass({ colorAttachments: [{ view: ctx.getCurrentTexture().createView(), loadOp: 'clear', storeOp: 'store', clearValue: { r: 1, g: 0, b: 0, a: 1 } }] }).end();
      view.queue.submit([enc.finish()]);
      await new Promise((r) => requestAnimationFrame(r));
    }
    await new Promise((r) => setTimeout(r, 1000));
    try {
      const buf = compute.createBuffer({ size: 16, usage: GPUBufferUsage.MAP_READ | GPUBufferUsage.COPY_DST });
      await buf.mapAsync(GPUMapMode.READ);
      log.push('compute device: mapAsync ok');
    } catch (e) {
      log.push(`compute device: mapAsync failed: ${e.message}`);
    }
    return log;
  });
  const png = await page.locator('#c').screenshot();
  // Decode the screenshot in the page: is the centre red?
  const centre = await page.evaluate(async (b64) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = document.createElement('canvas');
    c.width = img.naturalWidth;
    c.height = img.naturalHeight;
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    return Array.from(g.getImageData(c.width >> 1, c.height >> 1, 1, 1).data);
  }, png.toString('base64'));
  for (const line of log) console.log(line);
  const red = centre[0] > 200 && centre[1] < 50 && centre[2] < 50;
  console.log(`screenshot centre rgba(${centre.join(',')}): ${red ? 'the canvas presents' : 'the canvas is blank'}`);
  process.exitCode = red && log.includes('compute device: mapAsync ok') ? 0 : 1;
} finally {
  await browser.close();
  server.close();
}
