// Screenshots of the operator screen in every state of issue 17, at 1024x768, 1280x800
// and 1920x1080, for a person to look at (not a test: nothing is asserted beyond the
// states being reached). Run it like the e2e tests, with TCPCAL_BRIDGE and
// TCPCAL_WEB_DIR set; the PNGs go to TCPCAL_E2E_OUT (default target/e2e):
//   node screenshots.mjs
import path from 'node:path';
import { startBridge, launchBrowser, OUT_DIR } from './lib.mjs';

const SIZES = [[1024, 768], [1280, 800], [1920, 1080]];

async function shoot(page, name) {
  for (const [width, height] of SIZES) {
    await page.setViewportSize({ width, height });
    await page.waitForTimeout(600);
    const file = path.join(OUT_DIR, `${name}-${width}x${height}.png`);
    await page.screenshot({ path: file });
    console.log(file);
  }
}

async function operator(browser, bridge) {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  await page.goto(`${bridge.url}#token=${bridge.token}`);
  await page.locator('#status', { hasText: 'connected' }).waitFor({ timeout: 20000 });
  return page;
}

async function untilMove(page, n) {
  await page.waitForFunction((n) => {
    const m = /Running: move (\d+)/.exec(document.getElementById('run-status').textContent);
    return m && Number(m[1]) >= n;
  }, n, { timeout: 120000 });
}

async function withBridge(args, f) {
  const bridge = await startBridge(args);
  const browser = await launchBrowser();
  try {
    await f(browser, bridge);
  } finally {
    await browser.close();
    await bridge.stop();
  }
}

const only = process.argv[2];
const states = {
  async bridge(browser, bridge) {
    const page = await operator(browser, bridge);
    await page.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
    await shoot(page, 'idle');
    const second = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await second.goto(`${bridge.url}#token=${bridge.token}`);
    await second.locator('#banner:visible').waitFor({ timeout: 20000 });
    await page.click('#btn-start');
    await untilMove(page, 4);
    await shoot(page, 'running');
    await untilMove(second, 5);
    await shoot(second, 'second-operator');
    await second.close();
    await page.click('#btn-start');
    await page.locator('#restart-ask:visible').waitFor();
    await shoot(page, 'restart-ask');
    await page.click('#btn-restart-no');
    await page.click('#btn-pause');
    await page.locator('#btn-resume:visible').waitFor();
    await shoot(page, 'paused');
    await page.click('#btn-stop');
    await page.locator('#run-status', { hasText: 'Stopped by the operator' }).waitFor();
    await shoot(page, 'stopped');
    // Step mode: the next move waits for the confirmation, its target drawn as a ghost.
    await page.check('#mode-step');
    await page.click('#btn-start');
    await page.locator('#btn-confirm:enabled').waitFor({ timeout: 60000 });
    await page.waitForTimeout(1000);
    await shoot(page, 'step-preview');
    for (let i = 0; i < 3; i++) {
      await page.click('#btn-confirm');
      await page.waitForTimeout(300);
      await page.locator('#btn-confirm:enabled').waitFor({ timeout: 60000 });
    }
    await page.waitForTimeout(1000);
    await shoot(page, 'step-preview-4');
    await page.click('#btn-stop');
  },
  async lost(browser, bridge) {
    const page = await operator(browser, bridge);
    await page.click('#btn-start');
    await untilMove(page, 4);
    const listen = new URL(bridge.url).host;
    bridge.proc.kill('SIGKILL');
    await page.locator('#run-status', { hasText: 'Bridge lost at move' }).waitFor({ timeout: 10000 });
    await shoot(page, 'fault-bridge-lost');
    const again = await startBridge(['--camera-fps', '5'], listen);
    try {
      await page.locator('#run-status', { hasText: 'The run was lost at move' }).waitFor({ timeout: 20000 });
      await page.locator('#btn-start:enabled').waitFor({ timeout: 20000 });
      await shoot(page, 'fault-lost-reconnected');
    } finally {
      await again.stop();
    }
  },
  async nocontroller(browser, bridge) {
    const page = await operator(browser, bridge);
    await page.locator('#light-robot.bad').waitFor({ timeout: 20000 });
    await shoot(page, 'fault-no-controller');
  },
  async nocamera(browser, bridge) {
    const page = await operator(browser, bridge);
    await page.locator('#light-camera.bad').waitFor({ timeout: 20000 });
    await shoot(page, 'fault-no-camera');
  },
  async demo(browser, bridge) {
    const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    await page.goto(`${bridge.url}?demo&cell=cone45_vga`);
    await page.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
    await page.fill('#speed', '100');
    await page.click('#btn-start');
    await page.locator('#tool-data', { hasText: 'TOOL_DATA' }).waitFor({ timeout: 300000 });
    await page.fill('#tool-number', '3');
    await page.click('#btn-copy');
    await page.waitForTimeout(500);
    await shoot(page, 'result');
    await page.selectOption('#cell-select', 'impossible/tool_never_in_view.json');
    await page.click('#btn-start');
    await page.locator('#run-status', { hasText: 'Failed' }).waitFor({ timeout: 120000 });
    await shoot(page, 'fault-tool-not-in-view');
  },
};
const args = {
  bridge: ['--camera-fps', '5'],
  lost: ['--camera-fps', '5'],
  nocontroller: ['--robot', 'kvp://127.0.0.1:1', '--camera', 'pattern'],
  nocamera: ['--camera', 'none'],
  demo: [],
};
for (const [name, f] of Object.entries(states)) {
  if (only && only !== name) continue;
  await withBridge(args[name], f);
}
